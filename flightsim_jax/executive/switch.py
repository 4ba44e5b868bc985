"""Model selection at run time inside one compiled program (DESIGN 4.5).

A slot whose model changes at events holds a :class:`Switch`: every candidate model used by the mission,
plus an integer ``index`` leaf that events set. Calls (``__call__`` and any other method of the slot's
interface, e.g. ``gravity.mu()`` or ``mass.jettison(m)``) dispatch with ``lax.switch``; under ``vmap`` the
candidates are all computed and selected, so samples can follow different model sequences.
"""

import equinox as eqx
import jax
import jax.numpy as jnp


class Switch(eqx.Module):
    """The candidate models of one slot and the index of the selected one."""

    candidates: tuple
    index: jnp.ndarray  # int32 scalar

    def _dispatch(self, method: str, *args):
        branches = [lambda *a, c=c: getattr(c, method)(*a) for c in self.candidates]
        return jax.lax.switch(self.index, branches, *args)

    def __call__(self, *args):
        return self._dispatch("__call__", *args)

    def __getattr__(self, name):
        # only reached for names that are not fields: forward the slot interface's methods
        if name.startswith("_") or name in ("candidates", "index"):
            raise AttributeError(name)
        missing = [type(c).__name__ for c in self.candidates if not callable(getattr(c, name, None))]
        if missing:
            raise AttributeError(f"Switch forwards the slot interface's methods only; {name!r} is not a method of "
                                 f"{missing}")
        return lambda *args: self._dispatch(name, *args)
