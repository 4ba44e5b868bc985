"""The deck's ``[plane]`` section: the target orbit plane, and the values deck fields take from it by name.

::

    [plane]
    inclination_deg = 51.6
    pass = "ascending"         # the launch is on the plane's ascending (northbound) or descending pass
    raan_deg = 211.0           # optional: a RAAN-fixed plane (needs initial.epoch); without it, the plane
                               # through the launch site at t0
    insertion_speed = 7784.0   # [m/s] inertial speed at insertion: needed by plane.launch_azimuth_deg

Any ``*_deg`` value of ``[initial]`` or of an event's inputs (an element of a vector too) may be one of the names
``"plane.inclination_deg"``, ``"plane.raan_deg"`` and ``"plane.launch_azimuth_deg"``: input processing puts the
number in its place (:mod:`flightsim_jax.gnc.planes`: the site's geocentric direction on the first event's Earth
model at t0, dated by ``initial.epoch`` where given). So a guidance law's ``target_inclination_deg``,
``target_raan_deg`` and the first stage's heading follow the mission's plane instead of numbers worked out by hand.
"""

import dataclasses
import math

from .._checks import deck_error, deck_number, deck_table, did_you_mean
from ..environment.earth import earth_angle
from ..gnc import planes

NAMES = ("plane.inclination_deg", "plane.raan_deg", "plane.launch_azimuth_deg")
"""The names a ``*_deg`` deck value may take."""
KEYS = {"inclination_deg", "pass", "raan_deg", "insertion_speed"}
PASSES = ("ascending", "descending")


def references(spec):
    """``(deck path, key, name, where to put it)`` of every value that names the plane (a string ``plane.*``) in
    ``[initial]`` and in event input parameters, whole or one element of a vector."""
    found = []

    def visit(path, key, value, put):
        if isinstance(value, str) and value.startswith("plane."):
            found.append((path, key, value, put))
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                if isinstance(v, str) and v.startswith("plane."):
                    found.append((f"{path}[{i}]", key, v, (put, i)))

    for key, value in spec.initial.items():
        visit(f"initial.{key}", key, value, ("initial", key))
    for k, e in enumerate(spec.events):
        for slot, inp in e.inputs.items():
            for key, value in inp.params.items():
                visit(f"events[{k}] ({e.name}).{slot}.{key}", key, value, ("event", k, slot, key))
    return found


def check(spec, section):
    """The ``[plane]`` section's keys and values, checked (deck fields named): ``(inclination, descending, raan or
    None, insertion speed or None)``, angles in radians."""
    deck_table("plane", section, KEYS, required=("inclination_deg",))
    if "pass" not in section:
        raise deck_error("plane.pass", f"missing (the launch's pass of the plane over the site: one of {PASSES})")
    inclination_deg = deck_number("plane.inclination_deg", section["inclination_deg"], minimum=0.0)
    if inclination_deg > 180.0:
        raise deck_error("plane.inclination_deg",
                         f"expected an inclination within [0, 180] deg, got {inclination_deg!r}")
    inclination = math.radians(inclination_deg)
    if section["pass"] not in PASSES:
        raise deck_error("plane.pass", f"expected one of {list(PASSES)}, got {section['pass']!r}"
                         f"{did_you_mean(section['pass'], PASSES)}")
    raan = None
    if "raan_deg" in section:
        if "epoch" not in spec.initial:
            raise deck_error("plane.raan_deg", "a RAAN names a plane only at a date: give initial.epoch (without "
                             "one, leave raan_deg out for the plane through the launch site at t0)")
        raan = math.radians(deck_number("plane.raan_deg", section["raan_deg"]))
    speed = (deck_number("plane.insertion_speed", section["insertion_speed"], minimum=0.0, exclusive=True)
             if "insertion_speed" in section else None)
    return inclination, section["pass"] == "descending", raan, speed


def with_plane_values(spec, earth_of):
    """``spec`` with every value that names the plane replaced by its number (degrees); ``earth_of()`` gives the
    first event's Earth model (dated), built only where the plane is used. Unchanged where nothing names it;
    refused, naming the field, where a name is unknown, is used outside a ``*_deg`` key, or needs what the section
    does not give."""
    refs = references(spec)
    if not refs and spec.plane is None:
        return spec
    for path, key, name, _ in refs:
        if spec.plane is None:
            raise deck_error(path, f"is {name!r}, but the deck has no [plane] section")
        if name not in NAMES:
            raise deck_error(path, f"unknown plane value {name!r} (one of {list(NAMES)}){did_you_mean(name, NAMES)}")
        if not key.endswith("_deg"):
            raise deck_error(path, f"is {name!r}, an angle in degrees: give it to a *_deg key")
    inclination, descending, raan, speed = check(spec, spec.plane)
    earth = earth_of()
    lat, lon, alt = (deck_number(f"initial.{k}", spec.initial.get(k)) for k in ("latitude_deg", "longitude_deg",
                                                                                "altitude_m"))
    phi, lam, rho = (float(x) for x in planes.site_direction(earth, math.radians(lat), math.radians(lon), alt))
    planes.check_direct_ascent("plane.inclination_deg", phi, inclination)
    t0 = deck_number("initial.t0", spec.initial.get("t0", 0.0))
    if raan is None:
        raan = float(planes.plane_raan(phi, lam, inclination, float(earth_angle(earth, t0)), descending))
    values = {"plane.inclination_deg": math.degrees(inclination), "plane.raan_deg": math.degrees(raan)}
    for path, _, name, _ in refs:
        if name == "plane.launch_azimuth_deg" and speed is None:
            raise deck_error(path, "is 'plane.launch_azimuth_deg', which needs plane.insertion_speed [m/s]")
    if speed is not None:
        values["plane.launch_azimuth_deg"] = math.degrees(float(planes.launch_azimuth(
            phi, inclination, speed, float(earth.omega) * rho, descending)))
    return _substituted(spec, refs, values)


def _substituted(spec, refs, values):
    initial = dict(spec.initial)
    events = list(spec.events)
    for _, _, name, put in refs:
        where, element = (put[0], put[1]) if isinstance(put[0], tuple) else (put, None)
        if where[0] == "initial":
            initial[where[1]] = _put(initial[where[1]], element, values[name])
        else:
            _, k, slot, key = where
            e = events[k]
            inp = e.inputs[slot]
            params = {**inp.params, key: _put(inp.params[key], element, values[name])}
            events[k] = dataclasses.replace(e, inputs={**e.inputs, slot: dataclasses.replace(inp, params=params)})
    return dataclasses.replace(spec, initial=initial, events=tuple(events))


def _put(value, element, number):
    if element is None:
        return number
    out = list(value)
    out[element] = number
    return tuple(out) if isinstance(value, tuple) else out
