"""Structure models: mass properties (mass, inertia, propellant remaining).

The mass itself is integrated in the state (``dm/dt = -mass_flow``); these models give the inertia of
the current configuration, its centre of mass (body axes from the body reference point, the point engine
positions are measured from) and the propellant left in the burning stage, ``m - burnout_mass``.
Stage jettison is a state jump applied by the executive at an event (DESIGN 4.3).
"""

from typing import ClassVar, final

import equinox as eqx
import jax.numpy as jnp

import numpy as np

from .._checks import check_finite, check_index, check_positive, check_scalars, check_shape, fail, is_concrete
from ._base import AbstractMass, MassProperties


def _value_or_none(x):
    return float(np.asarray(x)) if is_concrete(x) else None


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
    """Constant inertia tensor and centre of mass; propellant remaining ``m - burnout_mass``."""

    inertia: jnp.ndarray  # [kg m^2], body axes, (3, 3)
    burnout_mass: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0.0))  # [kg]
    cg: jnp.ndarray = eqx.field(default_factory=lambda: jnp.zeros(3))  # centre of mass [m], body axes, (3,)
    has_stages: ClassVar[bool] = False

    def jettison(self, m):
        return m

    def __check_init__(self):
        _check_inertia("RigidMass.inertia", self.inertia)
        check_scalars(self, "burnout_mass")
        check_positive("RigidMass.burnout_mass", self.burnout_mass, allow_zero=True)
        check_shape("RigidMass.cg", self.cg, (3,))
        check_finite("RigidMass.cg", self.cg)

    def __call__(self, m):
        return MassProperties(m, self.inertia, m - self.burnout_mass, self.cg)


@final
class VariableMass(AbstractMass):
    """Inertia and centre of mass interpolated linearly in propellant used between the full and the burnt-out
    vehicle (one stage; a later stage's values are set at its event).

    With ``u = clip((full_mass - m) / (full_mass - burnout_mass), 0, 1)``: ``I = I_full + u (I_burnout - I_full)``
    and ``cg = cg_full + u (cg_burnout - cg_full)``. Linear in the propellant used is exact for the CG of a
    propellant load whose own CG stays put (mass-weighted mean); for the inertia (and for a draining tank) it is
    the usual first approximation (Zipfel, *Modeling and Simulation of Aerospace Vehicle Dynamics*, 2nd ed.,
    section 10.3.3).
    """

    full_mass: jnp.ndarray  # [kg]
    burnout_mass: jnp.ndarray  # [kg]
    inertia_full: jnp.ndarray  # about the full vehicle's CG [kg m^2], body axes, (3, 3)
    inertia_burnout: jnp.ndarray  # about the burnt-out vehicle's CG [kg m^2], body axes, (3, 3)
    cg_full: jnp.ndarray = eqx.field(default_factory=lambda: jnp.zeros(3))  # [m], body axes, (3,)
    cg_burnout: jnp.ndarray = eqx.field(default_factory=lambda: jnp.zeros(3))  # [m], body axes, (3,)
    has_stages: ClassVar[bool] = False

    def jettison(self, m):
        return m

    def __check_init__(self):
        check_scalars(self, "full_mass", "burnout_mass")
        check_positive("VariableMass.full_mass", self.full_mass)
        check_positive("VariableMass.burnout_mass", self.burnout_mass)
        _check_inertia("VariableMass.inertia_full", self.inertia_full)
        _check_inertia("VariableMass.inertia_burnout", self.inertia_burnout)
        for name in ("cg_full", "cg_burnout"):
            check_shape(f"VariableMass.{name}", getattr(self, name), (3,))
            check_finite(f"VariableMass.{name}", getattr(self, name))
        full, burnout = _value_or_none(self.full_mass), _value_or_none(self.burnout_mass)
        if full is not None and burnout is not None and not burnout < full:
            fail("VariableMass.burnout_mass", f"must be < full_mass (got {burnout} >= {full})")

    def __call__(self, m):
        used = jnp.clip((self.full_mass - m) / (self.full_mass - self.burnout_mass), 0.0, 1.0)
        inertia = self.inertia_full + used * (self.inertia_burnout - self.inertia_full)
        cg = self.cg_full + used * (self.cg_burnout - self.cg_full)
        return MassProperties(m, inertia, m - self.burnout_mass, cg)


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
