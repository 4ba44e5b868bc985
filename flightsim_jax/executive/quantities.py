"""Named quantities that criteria test and output requests save: the one definition of each.

A quantity is any name of :func:`flightsim_jax.dynamics.vector_field.flatten_outputs` (``"altitude"``,
``"air.mach"``, ``"guidance.v_go_magnitude"`` …), an integrated extra (``"extras.NAME"``), or one of the
derived quantities of :data:`DERIVED`; one component of a vector quantity is named by its index, from 0
(``"control.moment_body[1]"``, ``"body_rates[2]"``), so criteria, which test scalars, can test it. SI units
throughout.

Orbital elements are two-body elements about the gravity model's ``mu()`` (Vallado's RV2COE,
:func:`flightsim_jax._math.orbits.orbital_elements`). Apsis *altitudes* are apsis radii less the Earth
model's :meth:`~flightsim_jax.environment._base.AbstractEarth.reference_radius` (the equatorial radius of
WGS-84), not geodetic heights.
"""

import re

import jax.numpy as jnp

from .._math.orbits import orbital_elements
from .._math.quaternion import safe_norm

ANGULAR_RATE_EXTRA = "angular_rate"
"""The integrated output ``|r x v| / r^2`` [rad/s]: the angle the radius vector has travelled [rad]. Missions
integrate it from the first event (see :func:`flightsim_jax.mission.build.build_mission`); ``orbits`` needs it."""


def _element(key, minus_radius=False):
    def f(t, y, out, models):
        el = orbital_elements(y.r, y.v, models.gravity.mu())[key]
        return el - models.earth.reference_radius() if minus_radius else el

    return f


DERIVED = {
    "time": lambda t, y, out, models: jnp.asarray(t, dtype=float),
    "mass": lambda t, y, out, models: y.m,
    "body_rates": lambda t, y, out, models: y.w,
    "propellant": lambda t, y, out, models: out.mass.propellant,
    "mach": lambda t, y, out, models: out.air.mach,
    "dynamic_pressure": lambda t, y, out, models: out.air.dynamic_pressure,
    "orbits": lambda t, y, out, models: y.extras[ANGULAR_RATE_EXTRA] / (2.0 * jnp.pi),  # revolutions [-]
    "apoapsis_altitude": _element("apoapsis_radius", True),
    "periapsis_altitude": _element("periapsis_radius", True),
    "apoapsis_radius": _element("apoapsis_radius"),
    "periapsis_radius": _element("periapsis_radius"),
    "semi_major_axis": _element("semi_major_axis"),
    "eccentricity": _element("eccentricity"),
    "inclination": _element("inclination"),
    "raan": _element("raan"),  # right ascension of the ascending node [rad], from ECI x (two-body, osculating)
    "argument_of_latitude": _element("argument_of_latitude"),
    "orbital_energy": _element("energy"),
}
"""Derived quantities: name -> ``f(t, y, outputs, models)``."""

STATE_QUANTITIES = {
    "radius": lambda r, v: safe_norm(r),  # |r| [m], ECI
    "radial_velocity": lambda r, v: jnp.dot(r, v) / safe_norm(r),  # r̂·v [m/s]
    "horizontal_velocity": lambda r, v: safe_norm(v - (jnp.dot(r, v) / jnp.dot(r, r)) * r),  # |v - (r̂·v) r̂| [m/s]
}
"""Quantities of the ECI position and velocity alone, ``f(r, v)``: targeting computes them from the logged t⁻/t⁺
state itself, and criteria and outputs name them like any other (``radius`` is also the vector field's output of
the same name). Circular orbit of radius R: ``radius = R``, ``radial_velocity = 0``,
``horizontal_velocity = sqrt(mu/R)``: three smooth conditions, where the apsides (or the eccentricity, a norm)
have a kink at the circle that a Newton iteration cannot pass quadratically."""
JUMP_QUANTITIES = {
    "delta_v": lambda minus, plus: safe_norm(plus.v - minus.v),  # |v⁺ - v⁻| [m/s], ECI: the impulsive Δv at t⁰
    "mass_drop": lambda minus, plus: minus.m - plus.m,  # m⁻ - m⁺ [kg]: jettison and delta_mass at t⁰
}
"""Quantities of the jump across an event, ``f(t⁻ state, t⁺ state)`` (targeting's achieves; ``side`` is ignored
there, ``event`` cannot be the end): e.g. the total impulsive Δv of a mission is the sum of ``delta_v`` over its burn
events (an optimisation objective, :mod:`flightsim_jax.studies.optimization`)."""
DERIVED.update({name: (lambda f: lambda t, y, out, models: f(y.r, y.v))(f) for name, f in STATE_QUANTITIES.items()
                if name != "radius"})  # radius: the vector field's output

NEEDS_EXTRA = {"orbits": ANGULAR_RATE_EXTRA}
"""Derived quantities that exist only when the state integrates the named extra."""


_COMPONENT = re.compile(r"^(?P<base>.+)\[(?P<index>[0-9]+)\]$")


def quantity_names(flat_output_names, extras=()) -> set:
    """Every (whole) quantity name available, given the flat output names of a mission's vector field and the
    names of the state's integrated extras."""
    derived = {n for n in DERIVED if n not in NEEDS_EXTRA or NEEDS_EXTRA[n] in extras}
    return derived | set(flat_output_names) | {f"extras.{k}" for k in extras}


def component_names(shapes: dict) -> set:
    """The component names ``"NAME[i]"`` of the vector (1-D) quantities among ``shapes`` (name -> shape)."""
    return {f"{n}[{i}]" for n, shape in shapes.items() if len(shape) == 1 for i in range(shape[0])}


def quantity_value(name: str, t, y, out, flat, models):
    """Value of quantity ``name`` (a component ``"NAME[i]"``: element ``i`` of vector quantity ``NAME``); ``flat`` is
    ``flatten_outputs(out)``."""
    component = _COMPONENT.match(name)
    if component:
        return quantity_value(component["base"], t, y, out, flat, models)[int(component["index"])]
    if name in DERIVED:
        return DERIVED[name](t, y, out, models)
    if name.startswith("extras."):
        return y.extras[name.split(".", 1)[1]]
    return flat[name]
