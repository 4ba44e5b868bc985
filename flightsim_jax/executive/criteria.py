"""Event criteria: time-to-go-like functions that are positive before an event and cross zero at it
(DESIGN 4.1)."""

import equinox as eqx
import jax.numpy as jnp

from .._checks import InputError, check_finite, check_positive

DIRECTIONS = ("rising", "falling")


class Criterion(eqx.Module):
    """Fires when ``quantity`` crosses ``target`` in the given direction.

    ``g = (target - value) / scale`` for ``"rising"`` and ``(value - target) / scale`` for ``"falling"``;
    ``scale`` (in the quantity's units) makes ``g`` O(1) for the root finder.
    """

    quantity: str = eqx.field(static=True)
    target: jnp.ndarray
    direction: str = eqx.field(static=True, default="rising")
    scale: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(1.0))

    def __check_init__(self):
        if self.direction not in DIRECTIONS:
            raise InputError(f"criterion.direction must be one of {DIRECTIONS} (got {self.direction!r})")
        check_finite("criterion.target", self.target)
        check_positive("criterion.scale", self.scale)

    def g(self, value):
        """Normalised time-to-go of a quantity value: > 0 before the event, 0 at it."""
        d = self.target - value if self.direction == "rising" else value - self.target
        return d / self.scale


def criterion(quantity: str, target, direction: str = "rising", scale=1.0) -> Criterion:
    """Build a :class:`Criterion` from Python numbers."""
    return Criterion(quantity, jnp.asarray(target, dtype=float), direction, jnp.asarray(scale, dtype=float))
