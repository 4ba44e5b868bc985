"""Running a notebook top to bottom in an IPython kernel *inside the test process* (``ipykernel.inprocess``).

A notebook run in its own kernel process (nbclient) traces and compiles every program it uses again: nothing that
the tests beside it compiled is in that process's memory, and the persistent compilation cache shares only XLA's part
of a compile, not the tracing. In the test process the notebook's calls hit the programs the tests compiled (one
jit cache), so a notebook can show the expensive studies (the bundled mission targeted) at the cost of running them.

It is a real kernel (the shell, magics, rich display, ``%matplotlib inline`` figures as ``image/png`` outputs, as in
a kernel process), with a fresh namespace per notebook and the process's matplotlib backend restored after it; cells run in order, and the first cell that raises fails the test with its
traceback. nbclient cannot drive an in-process kernel (its client API differs), hence this small executor: one
``execute`` request per code cell, the outputs read off the IOPub channel until the kernel is idle again.
"""

import os
from contextlib import chdir
from pathlib import Path

import nbformat

os.environ.setdefault("PYDEVD_DISABLE_FILE_VALIDATION", "1")  # ipykernel's debugger warns about frozen modules

from ipykernel.inprocess.manager import InProcessKernelManager  # noqa: E402

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
OUTPUTS = ("stream", "display_data", "execute_result", "error")


class CellError(AssertionError):
    """A notebook cell raised; the message holds the cell's source and the kernel's traceback."""


def _run_cell(client, source):
    """Execute one cell: ``(reply content, outputs)``. The in-process kernel runs the cell synchronously inside
    ``execute``; its messages are then on the IOPub channel, ending with the idle status of this request (stream
    messages carry the kernel's own parent header, not the request's, so they are taken by position)."""
    msg_id = client.execute(source, store_history=False)
    outputs = []
    while True:
        msg = client.get_iopub_msg(timeout=10)
        kind = msg["msg_type"]
        if kind == "status" and msg["content"]["execution_state"] == "idle" \
                and msg["parent_header"].get("msg_id") == msg_id:
            break
        if kind in OUTPUTS:
            outputs.append(nbformat.v4.output_from_msg(msg))
    reply = client.get_shell_msg(timeout=10)
    return reply["content"], outputs


def execute(path: Path, cwd: Path | None = None):
    """Run the notebook at ``path`` top to bottom in a fresh in-process kernel, working directory ``cwd`` (default:
    the notebook's folder). Returns the notebook with its outputs filled in; raises :class:`CellError` at the first
    cell that fails."""
    import matplotlib
    import matplotlib.pyplot

    nb = nbformat.read(path, as_version=4)
    backend = matplotlib.get_backend()
    manager = InProcessKernelManager()
    manager.start_kernel()
    client = manager.client()
    client.start_channels()
    try:
        manager.kernel.shell.reset(new_session=True)  # the shell is a process-wide singleton: no earlier names
        _run_cell(client, "%matplotlib inline")  # as a kernel process starts (ipykernel sets MPLBACKEND there)
        with chdir(cwd or path.parent):
            for i, cell in enumerate(nb.cells):
                if cell.cell_type != "code":
                    continue
                reply, cell.outputs = _run_cell(client, cell.source)
                if reply["status"] != "ok":
                    trace = "\n".join(reply.get("traceback", []))
                    raise CellError(f"{path.name}, cell {i}:\n{cell.source}\n\n{reply.get('ename')}: "
                                    f"{reply.get('evalue')}\n{trace}")
    finally:
        client.stop_channels()
        manager.shutdown_kernel()
        matplotlib.pyplot.switch_backend(backend)  # the test process's own again
    return nb


def texts_and_images(nb):
    """All text the code cells printed (one string), and the number of PNG images they displayed."""
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    return "".join(o.get("text", "") for o in outputs), sum("image/png" in o.get("data", {}) for o in outputs)
