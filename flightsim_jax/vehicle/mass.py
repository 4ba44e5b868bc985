"""Structure models: mass properties (mass, inertia, propellant remaining).

The mass itself is integrated in the state (``dm/dt = -mass_flow``); these models give the inertia of
the current configuration and the propellant left in the burning stage, ``m - burnout_mass``.
Stage jettison is a state jump applied by the executive at an event (DESIGN 4.3).
"""

from typing import ClassVar, final

import equinox as eqx
import jax.numpy as jnp

from .._checks import check_index, check_positive, check_scalars, check_shape
from ._base import AbstractMass, MassProperties


def _check_inertia(field, inertia):
    check_shape(field, inertia, (3, 3))
    check_positive(f"{field} diagonal", jnp.diag(jnp.asarray(inertia)))


@final
class NullMass(AbstractMass):
    """Unity transfer: unit inertia tensor, no propellant bookkeeping (all mass counts as propellant), no
    stages."""

    has_stages: ClassVar[bool] = False

    def jettison(self, m):
        return m

    def __call__(self, m):
        return MassProperties(m, jnp.eye(3), m)


@final
class RigidMass(AbstractMass):
    """Constant inertia tensor; propellant remaining ``m - burnout_mass``."""

    inertia: jnp.ndarray  # [kg m^2], body axes, (3, 3)
    burnout_mass: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0.0))  # [kg]
    has_stages: ClassVar[bool] = False

    def jettison(self, m):
        return m

    def __check_init__(self):
        _check_inertia("RigidMass.inertia", self.inertia)
        check_scalars(self, "burnout_mass")
        check_positive("RigidMass.burnout_mass", self.burnout_mass, allow_zero=True)

    def __call__(self, m):
        return MassProperties(m, self.inertia, m - self.burnout_mass)


@final
class VariableMass(AbstractMass):
    """Inertia interpolated linearly in propellant used between the full and the burnt-out vehicle."""

    full_mass: jnp.ndarray  # [kg]
    burnout_mass: jnp.ndarray  # [kg]
    inertia_full: jnp.ndarray  # [kg m^2], (3, 3)
    inertia_burnout: jnp.ndarray  # [kg m^2], (3, 3)
    has_stages: ClassVar[bool] = False

    def jettison(self, m):
        return m

    def __check_init__(self):
        check_scalars(self, "full_mass", "burnout_mass")
        check_positive("VariableMass.full_mass", self.full_mass)
        check_positive("VariableMass.burnout_mass", self.burnout_mass)
        _check_inertia("VariableMass.inertia_full", self.inertia_full)
        _check_inertia("VariableMass.inertia_burnout", self.inertia_burnout)

    def __call__(self, m):
        used = jnp.clip((self.full_mass - m) / (self.full_mass - self.burnout_mass), 0.0, 1.0)
        inertia = self.inertia_full + used * (self.inertia_burnout - self.inertia_full)
        return MassProperties(m, inertia, m - self.burnout_mass)


@final
class StagedMass(AbstractMass):
    """A stack of stages burnt bottom-up, plus a payload.

    ``stage`` is the index of the burning stage; stages below it are gone. The burnout mass of the current
    configuration is the payload, all remaining dry masses and the propellant of the stages above.
    Inertia: ``inertia_per_kg`` scales a normalised tensor with the current mass (a documented crude
    model; use ``VariableMass`` for tabulated inertia).
    """

    dry_masses: jnp.ndarray  # dry mass of each stage [kg], (n,)
    propellant_masses: jnp.ndarray  # loaded propellant of each stage [kg], (n,)
    payload_mass: jnp.ndarray  # [kg]
    stage: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0))  # burning stage index [-]
    inertia_per_kg: jnp.ndarray = eqx.field(default_factory=lambda: jnp.eye(3))  # [m^2], (3, 3)
    has_stages: ClassVar[bool] = True

    def __check_init__(self):
        check_shape("StagedMass.dry_masses", self.dry_masses, (-1,))
        check_shape("StagedMass.propellant_masses", self.propellant_masses, (jnp.shape(self.dry_masses)[0],))
        check_positive("StagedMass.dry_masses", self.dry_masses)
        check_positive("StagedMass.propellant_masses", self.propellant_masses, allow_zero=True)
        check_scalars(self, "payload_mass", "stage")
        check_positive("StagedMass.payload_mass", self.payload_mass, allow_zero=True)
        check_index("StagedMass.stage", self.stage, jnp.shape(self.dry_masses)[0])

    def burnout_mass(self):
        """Mass [kg] of the current configuration with the burning stage's propellant spent."""
        idx = jnp.arange(self.dry_masses.shape[0])
        present = idx >= self.stage
        above = idx > self.stage
        return self.payload_mass + jnp.sum(jnp.where(present, self.dry_masses, 0.0)) + jnp.sum(
            jnp.where(above, self.propellant_masses, 0.0)
        )

    def liftoff_mass(self):
        """Total mass [kg] with every stage loaded."""
        return self.payload_mass + jnp.sum(self.dry_masses) + jnp.sum(self.propellant_masses)

    def jettison(self, m):
        """The stack above the burning stage: its dry mass and any propellant left in it go, whatever ``m``."""
        return self.burnout_mass() - self.dry_masses[self.stage]

    def __call__(self, m):
        return MassProperties(m, self.inertia_per_kg * m, m - self.burnout_mass())
