"""Control models."""

from typing import final

import jax.numpy as jnp

from ._base import AbstractControl, ControlOut


@final
class NullControl(AbstractControl):
    """Unity transfer: the commanded attitude and throttle are achieved exactly, no control moment."""

    def __call__(self, cmd, nav):
        return ControlOut(cmd.q_eci_body, cmd.throttle, jnp.zeros(3))
