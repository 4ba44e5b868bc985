"""Vehicle slots: structure (mass), propulsion, aerodynamics."""

from ._base import (
    AbstractAerodynamics as AbstractAerodynamics,
    AbstractMass as AbstractMass,
    AbstractPropulsion as AbstractPropulsion,
    AirData as AirData,
    ForcesMoments as ForcesMoments,
    MassProperties as MassProperties,
    PropulsionOut as PropulsionOut,
)
from .aerodynamics import (
    BodyCoefficients as BodyCoefficients,
    ConstantDrag as ConstantDrag,
    LaunchVehicleAerodynamics as LaunchVehicleAerodynamics,
    MachTableDrag as MachTableDrag,
    NullAerodynamics as NullAerodynamics,
)
from .mass import NullMass as NullMass, RigidMass as RigidMass, StagedMass as StagedMass, VariableMass as VariableMass
from .propulsion import (
    G0 as G0,
    GimballedRocketEngine as GimballedRocketEngine,
    NullPropulsion as NullPropulsion,
    RocketEngine as RocketEngine,
    TabulatedRocketEngine as TabulatedRocketEngine,
    gimbal_direction as gimbal_direction,
)
