"""Tabulated data: one- and two-dimensional tables with validated breakpoints.

Tables are ``eqx.Module`` leaves (breakpoints and values are arrays), so they can be dispersed under
``vmap`` and differentiated. Linear (1-D) or bilinear (2-D) interpolation, held constant beyond the end
breakpoints in each variable.
"""

import abc

import equinox as eqx
import jax
import jax.numpy as jnp

from .._checks import InputError, check_increasing, fail


class AbstractTable(eqx.Module):
    """A table: values interpolated over strictly increasing breakpoints, end values held beyond them. Code that
    asks whether a field is a table (input processing, table naming) asks ``isinstance(x, AbstractTable)``."""

    @abc.abstractmethod
    def __call__(self, *x):
        """The interpolated value at the point ``x`` (one coordinate per table variable)."""


class Table1D(AbstractTable):
    """``y(x)`` by linear interpolation over strictly increasing breakpoints ``x``.

    ``values`` has shape ``(n,)`` or ``(n, k)`` for ``n`` breakpoints; the output has shape ``()`` or
    ``(k,)``. End values are held beyond the table.
    """

    breakpoints: jnp.ndarray
    values: jnp.ndarray
    name: str = eqx.field(static=True, default="table")

    def __init__(self, breakpoints, values, name: str = "table"):
        self.name = name
        bp = jnp.asarray(breakpoints, dtype=float)
        vals = jnp.asarray(values, dtype=float)
        check_increasing(f"{name}.breakpoints", bp)
        if vals.shape[:1] != bp.shape:
            raise InputError(
                f"{name}.values must have one row per breakpoint: {bp.shape[0]} breakpoints, "
                f"values of shape {vals.shape}"
            )
        self.breakpoints = bp
        self.values = vals

    def __call__(self, x):
        if self.values.ndim == 1:
            return jnp.interp(x, self.breakpoints, self.values)
        return jnp.stack(
            [jnp.interp(x, self.breakpoints, self.values[:, j]) for j in range(self.values.shape[1])], -1
        )


class Table2D(AbstractTable):
    """``z(x1, x2)`` by bilinear interpolation over strictly increasing breakpoints ``x1`` (``breakpoints``,
    ``(n1,)``) and ``x2`` (``breakpoints_2``, ``(n2,)``); ``values[i, j] = z(x1_i, x2_j)``, shape ``(n1, n2)``;
    scalar output. Each variable is clamped to its end breakpoints (end values held beyond the table in each).

    Evaluated as each row interpolated linearly at ``x2``, then across the rows at ``x1`` (both
    ``jnp.interp``): in a cell ``[x1_i, x1_i+1] x [x2_j, x2_j+1]`` that is exactly the bilinear interpolant
    ``z = (1-s)(1-t) z_ij + (1-s) t z_ij+1 + s (1-t) z_i+1j + s t z_i+1j+1`` (``s``, ``t`` the fractions of the
    cell in ``x1``, ``x2``); continuous, piecewise smooth, differentiable and vmappable like :class:`Table1D`.
    """

    breakpoints: jnp.ndarray
    breakpoints_2: jnp.ndarray
    values: jnp.ndarray
    name: str = eqx.field(static=True, default="table")

    def __init__(self, breakpoints, breakpoints_2, values, name: str = "table"):
        self.name = name
        bp = jnp.asarray(breakpoints, dtype=float)
        bp2 = jnp.asarray(breakpoints_2, dtype=float)
        vals = jnp.asarray(values, dtype=float)
        check_increasing(f"{name}.breakpoints", bp)
        check_increasing(f"{name}.breakpoints_2", bp2)
        if vals.shape != bp.shape + bp2.shape:
            fail(f"{name}.values", f"must have one row per breakpoint and one column per breakpoints_2 element: "
                 f"shape {bp.shape + bp2.shape} expected, got {vals.shape}")
        self.breakpoints = bp
        self.breakpoints_2 = bp2
        self.values = vals

    def __call__(self, x1, x2):
        rows = jax.vmap(lambda row: jnp.interp(x2, self.breakpoints_2, row))(self.values)  # z(x1_i, x2), (n1,)
        return jnp.interp(x1, self.breakpoints, rows)
