"""Traced programs kept on disk across processes (``jax.export``), beside the persistent compilation cache.

JAX's persistent compilation cache (:mod:`flightsim_jax.studies.compilation_cache`) spares a new process XLA's part
of a compile, not the tracing: for a mission's derivative programs that is most of the cost (the bundled deck's
reverse-mode flight: ~65-95 s of tracing against ~150 s of XLA; its forward-mode Jacobian ~17 s against ~40 s). A
program wrapped with :func:`traced_once` is traced once per argument structure and exported (``jax.export``: its
StableHLO, serialised) into ``<cache>/exported/``; a later process with the same structure deserialises it and
only compiles, which the compilation cache then answers too. The result is the same program, so the same numbers.
:func:`compiled_once` does the same for a program compiled ahead of time on a given device, which may close over
arrays (a Monte Carlo study's block program, which holds the dispersed Program's values as constants: they enter
its key by value; :class:`~flightsim_jax.studies.montecarlo.ChunkRunner`).

Active while a persistent compilation cache directory is configured (``jax_compilation_cache_dir``: the studies and
the study commands set it, :func:`~flightsim_jax.studies.compilation_cache.enable_compilation_cache`) and equinox's
runtime checks return NaN instead of calling back to the host (``EQX_ON_ERROR=nan``, as study programs are traced:
:func:`~flightsim_jax.studies.compilation_cache.cacheable`); otherwise the wrapped function is called as it is.
Serialisation needs the ``flatbuffers`` package (a dependency).

An entry's key is a SHA-256 of everything the traced program depends on: the program's name, the package's source
files, the versions of JAX, jaxlib, diffrax, equinox and optimistix, the backend and its device count, float64,
equinox's runtime-error mode, and the arguments' structure with every array's shape and dtype and every other leaf's
value. Arguments whose structure names an object only by its address
(``<function f at 0x...>``: a closure, a ``Partial`` of a function) have no stable key and are traced as usual, as is
a program that cannot be exported (with a warning naming it).

An entry is two files: ``<key>.stablehlo`` (``Exported.serialize()``) and ``<key>.out``, the program's output
structure (the traced program returns its array leaves as a flat list) as JSON: ``None``, booleans, numbers and
strings as themselves, ``{"list": [...]}``, ``{"tuple": [...]}``, ``{"dict": [[key, value], ...]}`` and
``{"object": "module:qualname", "fields": [[name, value], ...]}`` for an instance of a dataclass (an equinox
Module) defined in ``flightsim_jax``, which is rebuilt as pytree unflattening builds one (``object.__new__``, then
its fields set): reading an entry calls no function named by the file, so a planted entry cannot run Python code,
and an output this format cannot describe is not exported. An entry is used only where its files belong to this
user and no other can write them (POSIX): the program file is still compiled and run as it is.
"""

import dataclasses
import functools
import hashlib
import importlib
import json
import os
import re
import stat
import tempfile
import warnings
from importlib import metadata
from pathlib import Path

import equinox as eqx
import equinox._errors as eqx_errors  # the runtime-error mode error_if reads when it is traced
import jax
import numpy as np

_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")
_VERSIONED = ("jax", "jaxlib", "diffrax", "equinox", "optimistix")
_UNEXPORTABLE = object()
_loaded = {}  # key -> (jitted call of the exported program, output skeleton) or _UNEXPORTABLE, for this process


@functools.cache
def _source_digest() -> str:
    """SHA-256 of the package's Python sources (their paths and bytes)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _directory():
    path = jax.config.jax_compilation_cache_dir
    return None if not path else Path(path) / "exported"


def program_key(name: str, args, constants=None) -> str | None:
    """The cache key of program ``name`` called with ``args`` (see the module docstring), or None when some part of
    the arguments has no stable description. ``constants``: a pytree that the program closes over (its arrays are
    constants of the traced program), described by value: every array's bytes too."""
    leaves, treedef = jax.tree.flatten(args)
    described = [f"{a.dtype}{a.shape}{getattr(a, 'weak_type', False)}" if eqx.is_array(a) else f"={a!r}"
                 for a in leaves]
    const_leaves, const_treedef = jax.tree.flatten(constants)
    valued = [f"{a.dtype}{a.shape}:{hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()}"
              if eqx.is_array(a) else f"={a!r}" for a in const_leaves]
    text = "\n".join([name, str(treedef), *described, "constants", str(const_treedef), *valued])
    if _ADDRESS.search(text):
        return None
    context = [*_context(), f"x64 {jax.config.jax_enable_x64}", f"EQX_ON_ERROR {eqx_errors.EQX_ON_ERROR}"]
    return hashlib.sha256("\n".join(context + [text]).encode()).hexdigest()


@functools.cache
def _context():
    devices = jax.devices()
    return (_source_digest(), *(f"{p} {metadata.version(p)}" for p in _VERSIONED),
            f"{devices[0].platform} x{len(devices)}")


def _export(fn, args, directory: Path, key: str):
    """Trace ``fn(*args)``, export it, write it under ``directory``; returns the loaded entry."""
    dynamic, static = eqx.partition(args, eqx.is_array)
    leaves, treedef = jax.tree.flatten(dynamic)
    outputs = {}

    def flat(*flat_leaves):
        out = fn(*eqx.combine(jax.tree.unflatten(treedef, flat_leaves), static))
        out_dynamic, out_static = eqx.partition(out, eqx.is_array)
        out_leaves, out_treedef = jax.tree.flatten(out_dynamic)
        # the output's structure: its static part, and its arrays' tree with integer leaves
        outputs["skeleton"] = (jax.tree.unflatten(out_treedef, list(range(len(out_leaves)))), out_static)
        outputs["treedef"] = out_treedef
        return out_leaves

    specs = [jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=getattr(a, "weak_type", False)) for a in leaves]
    try:
        exported = jax.export.export(jax.jit(flat))(*specs)
        serialized = exported.serialize()
        skeleton = _skeleton_bytes(outputs["skeleton"], outputs["treedef"])
    except Exception as err:  # noqa: BLE001 - a host callback, flatbuffers missing, an output JSON cannot describe
        warnings.warn(f"{key[:12]} ({fn.__name__}) is traced in every process: it cannot be exported ({err!r:.200})",
                      stacklevel=3)
        return _UNEXPORTABLE
    directory.mkdir(parents=True, exist_ok=True)
    for suffix, data in ((".out", skeleton), (".stablehlo", serialized)):  # the program last: it marks the entry
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{key}{suffix}.")  # a name of its own: other processes
        with os.fdopen(fd, "wb") as f:  # may be writing the same entry
            f.write(data)
        os.replace(tmp, directory / f"{key}{suffix}")
    return jax.jit(exported.call), outputs["skeleton"]


def _load(directory: Path, key: str):
    """The entry of ``key`` from ``directory``, or None where there is none (or it cannot be read: it is then written
    again)."""
    program, skeleton = directory / f"{key}.stablehlo", directory / f"{key}.out"
    if not (program.exists() and skeleton.exists()) or not (_own(program) and _own(skeleton)):
        return None
    try:
        out = _decode(json.loads(skeleton.read_bytes()))
        exported = jax.export.deserialize(bytearray(program.read_bytes()))
        return jax.jit(exported.call), out
    except Exception:  # noqa: BLE001 - a damaged entry (or one this version cannot read) is replaced
        return None


def _own(path: Path) -> bool:
    """Whether ``path`` belongs to this user and no other can write it (always true without POSIX owners)."""
    getuid = getattr(os, "getuid", None)
    if getuid is None:
        return True
    st = path.stat()
    return st.st_uid == getuid() and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)


_PACKAGE = __name__.partition(".")[0]


def _encode(x):
    """``x`` (an output skeleton's node) as JSON data (the module docstring's format); TypeError for anything else."""
    if x is None or type(x) in (bool, int, float, str):  # not a subclass (an enum): JSON would not keep its type
        return x
    if type(x) is list:
        return {"list": [_encode(v) for v in x]}
    if type(x) is tuple:
        return {"tuple": [_encode(v) for v in x]}
    if type(x) is dict:
        return {"dict": [[_encode(k), _encode(v)] for k, v in x.items()]}
    cls = type(x)
    if dataclasses.is_dataclass(cls) and _class(f"{cls.__module__}:{cls.__qualname__}") is cls:
        return {"object": f"{cls.__module__}:{cls.__qualname__}",
                "fields": [[f.name, _encode(getattr(x, f.name))] for f in dataclasses.fields(cls)]}
    raise TypeError(f"an output node of type {cls.__module__}.{cls.__qualname__}")


def _class(name: str):
    """The dataclass ``module:qualname`` of this package; ValueError for any other name."""
    module, _, qualname = name.partition(":")
    if module != _PACKAGE and not module.startswith(_PACKAGE + "."):
        raise ValueError(f"{name}: not a class of {_PACKAGE}")
    cls = importlib.import_module(module)
    for part in qualname.split("."):
        cls = getattr(cls, part)
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls) and cls.__module__ == module
            and cls.__qualname__ == qualname):
        raise ValueError(f"{name}: not a dataclass defined there")
    return cls


def _decode(x):
    """The skeleton node that :func:`_encode` wrote as ``x``."""
    if x is None or type(x) in (bool, int, float, str):
        return x
    if type(x) is not dict or len(x) != 1 and set(x) != {"object", "fields"}:
        raise ValueError(f"not a skeleton node: {x!r:.80}")
    if len(x) == 1:
        ((tag, items),) = x.items()
        if tag == "list":
            return [_decode(v) for v in items]
        if tag == "tuple":
            return tuple(_decode(v) for v in items)
        if tag == "dict":
            return {_decode(k): _decode(v) for k, v in items}
        raise ValueError(f"not a skeleton node: {tag!r:.80}")
    cls = _class(x["object"])
    fields = dict(x["fields"])
    if set(fields) != {f.name for f in dataclasses.fields(cls)}:
        raise ValueError(f"{x['object']}: other fields than the class's")
    obj = object.__new__(cls)  # as unflattening builds one (equinox's Module, a registered dataclass)
    for name, value in fields.items():
        object.__setattr__(obj, name, _decode(value))
    return obj


def _skeleton_bytes(skeleton, treedef) -> bytes:
    """The ``.out`` file of an output skeleton; TypeError where the format cannot describe it exactly."""
    data = json.dumps(_encode(skeleton)).encode()
    again = _decode(json.loads(data))
    if jax.tree.structure(again[0]) != treedef or json.dumps(_encode(again)).encode() != data:
        raise TypeError("the output structure does not survive its JSON form")
    return data


def _entry(name: str, fn, args, constants=None):
    """The exported program of ``fn`` at ``args``' structure (loaded, or traced and written now): ``(jitted call of
    its array leaves, output skeleton)``; None where the cache does not apply to this call (module docstring)."""
    # equinox's runtime checks are host callbacks unless they return NaN: such a program cannot be exported; and
    # an exported program is not transformed further (under vmap, say): it is traced into the enclosing one
    traced = any(isinstance(a, jax.core.Tracer) for a in jax.tree.leaves(args))
    directory = _directory() if eqx_errors.EQX_ON_ERROR == "nan" and not traced else None
    key = None if directory is None else program_key(name, args, constants)
    if key is None:
        return None
    entry = _loaded.get(key)
    if entry is None:
        entry = _load(directory, key) or _export(fn, args, directory, key)
        _loaded[key] = entry
    return None if entry is _UNEXPORTABLE else entry


def _arrays(args) -> list:
    return jax.tree.leaves(eqx.filter(args, eqx.is_array))


def _rebuild(skeleton, out_leaves):
    out_tree, out_static = skeleton
    return eqx.combine(jax.tree.unflatten(jax.tree.structure(out_tree), out_leaves), out_static)


def traced_once(name: str, fn):
    """``fn`` (a pure function of pytrees: its array leaves are the inputs, every other leaf is static), traced at most
    once per argument structure across processes while a compilation cache directory is configured (module
    docstring); ``name`` identifies the program in the key."""

    @functools.wraps(fn)
    def call(*args):
        entry = _entry(name, fn, args)
        if entry is None:
            return fn(*args)
        jitted, skeleton = entry
        return _rebuild(skeleton, jitted(*_arrays(args)))

    return call


def compiled_once(name: str, fn, args, device, constants):
    """``fn`` compiled ahead of time for ``args``' structure on ``device``, as ``jax.jit(fn).lower(*args).compile()``
    there, with its tracing shared across processes like :func:`traced_once`'s: a callable of arguments of that
    structure (their arrays on ``device``; the static leaves are those of ``args``). ``fn`` may close over arrays:
    ``constants`` is all that it closes over, and it enters the key by value (the exported program holds those
    arrays as constants, as the program traced here does). For a program compiled before it first runs (a Monte
    Carlo study's block: its compile time is reported apart from its run)."""
    placed = jax.device_put(args, device)
    entry = _entry(name, fn, args, constants)
    if entry is None:
        return jax.jit(fn).lower(*placed).compile()
    jitted, skeleton = entry
    compiled = jitted.lower(*_arrays(placed)).compile()
    return lambda *a: _rebuild(skeleton, compiled(*_arrays(a)))
