"""Sensors, guidance and control slots."""

from ._base import (
    AbstractControl as AbstractControl,
    AbstractGuidance as AbstractGuidance,
    AbstractSensors as AbstractSensors,
    ControlOut as ControlOut,
    GuidanceCommand as GuidanceCommand,
    Navigation as Navigation,
    NavigationError as NavigationError,
)
from .actuators import rate_limited_lag as rate_limited_lag
from .control import (
    AttitudeAutopilot as AttitudeAutopilot,
    DiscretePIRate as DiscretePIRate,
    NullControl as NullControl,
    attitude_error as attitude_error,
    pd_gains_for as pd_gains_for,
)
from .guidance import (
    ConstantAttitude as ConstantAttitude,
    LinearTangent as LinearTangent,
    NullGuidance as NullGuidance,
    PitchOver as PitchOver,
    PitchProgram as PitchProgram,
    TerminalVelocityRequired as TerminalVelocityRequired,
    VelocityRequired as VelocityRequired,
    VerticalRise as VerticalRise,
    ZeroLift as ZeroLift,
    launch_frame as launch_frame,
)
from .imu import IMU as IMU
from .navigation import StrapdownIMU as StrapdownIMU
from .peg import AscentGuidance as AscentGuidance, TerminalAscentGuidance as TerminalAscentGuidance
from .sensors import NullSensors as NullSensors
