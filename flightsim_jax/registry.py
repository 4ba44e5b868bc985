"""Model names, by slot: the one name -> class table, used only at the edge (decks, CLI).

Adding a model: write its class, re-export it, and add one line here; the shared registry test
(``tests/test_models.py``) then puts it through the common checks.
"""

from .dynamics import kinematics as kin
from .environment import atmosphere as atm, earth, gravity as grav, wind
from .gnc import control, guidance as gd, imu, navigation, peg, sensors
from .tracking import radar
from .vehicle import aerodynamics as aero, mass, propulsion as prop

MODELS = {
    "earth": {"wgs84": earth.EllipsoidalEarth, "spherical": earth.SphericalEarth, "null": earth.NullEarth},
    "gravity": {"null": grav.NullGravity, "point_mass": grav.PointMassGravity, "j2": grav.J2Gravity,
                "zonal": grav.ZonalGravity},
    "atmosphere": {"null": atm.NullAtmosphere, "exponential": atm.ExponentialAtmosphere,
                   "us1976": atm.US1976Atmosphere},
    "wind": {"null": wind.NullWind, "constant": wind.ConstantWind, "linear_shear": wind.LinearShearWind,
             "tabulated": wind.TabulatedWind},
    "sensors": {"null": sensors.NullSensors, "imu": imu.IMU, "imu_strapdown": navigation.StrapdownIMU},
    "guidance": {"null": gd.NullGuidance, "constant_attitude": gd.ConstantAttitude, "vertical_rise": gd.VerticalRise,
                 "pitch_over": gd.PitchOver, "zero_lift": gd.ZeroLift, "linear_tangent": gd.LinearTangent,
                 "pitch_program": gd.PitchProgram, "velocity_required": gd.VelocityRequired,
                 "velocity_required_terminal": gd.TerminalVelocityRequired,
                 "ascent": peg.AscentGuidance, "ascent_terminal": peg.TerminalAscentGuidance},
    "control": {"null": control.NullControl, "pi_rate_discrete": control.DiscretePIRate,
                "tvc_autopilot": control.AttitudeAutopilot},
    "propulsion": {"null": prop.NullPropulsion, "rocket": prop.RocketEngine,
                   "tabulated_rocket": prop.TabulatedRocketEngine,
                   "gimballed_rocket": prop.GimballedRocketEngine},
    "aerodynamics": {"null": aero.NullAerodynamics, "constant_drag": aero.ConstantDrag,
                     "mach_table_drag": aero.MachTableDrag, "body_coefficients": aero.BodyCoefficients,
                     "launch_vehicle": aero.LaunchVehicleAerodynamics},
    "mass": {"null": mass.NullMass, "rigid": mass.RigidMass, "variable": mass.VariableMass,
             "staged": mass.StagedMass},
    "tracking": {"null": radar.NullTracking, "ground_radar": radar.GroundRadar},  # stations: [[tracking.stations]]
    "translational": {"null": kin.NullTranslational, "newton_eci": kin.NewtonECI},
    "rotational": {"null": kin.NullRotational, "3dof": kin.ThreeDOFAttitude, "6dof": kin.RigidBody6DOF},
}

DEFAULTS = {"earth": "wgs84", "gravity": "null", "atmosphere": "null", "wind": "null", "sensors": "null",
            "guidance": "null", "control": "null", "propulsion": "null", "aerodynamics": "null", "mass": "null",
            "tracking": "null", "translational": "newton_eci", "rotational": "6dof"}
"""Model of each slot when the first event does not name one (as ``Models()``)."""

FIXED_SLOTS = ("earth", "translational", "rotational", "tracking")
"""Slots whose model may not change at a later event (their parameters may)."""
