"""The mission epoch and the Earth rotation angle (against IAU SOFA through pyerfa), and the launch-site plane
geometry of :mod:`flightsim_jax.gnc.planes` (against independent vector computations and a brute-force search)."""

import dataclasses
import math
from importlib import resources

import erfa
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax._checks import InputError
from flightsim_jax.environment.earth import EllipsoidalEarth, WGS84_OMEGA
from flightsim_jax.environment.epoch import earth_rotation_angle, parse_epoch
from flightsim_jax.gnc import planes
from flightsim_jax.gnc.peg import orbit_normal
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.mission.spec import SlotInput

EPOCHS = ("2000-01-01T12:00:00Z", "2027-03-01T14:30:00.25Z", "1980-06-30T23:59:59.999Z")


@pytest.mark.parametrize("text", EPOCHS)
def test_earth_rotation_angle_matches_sofa(text):
    """The two-part Julian date of the epoch against SOFA's ``dtf2d`` (UTC) and the Earth rotation angle against
    ``era00``, to 1e-12 rad: the same formula summed the same way, so the difference is rounding (measured 0)."""
    d1, d2 = parse_epoch("initial.epoch", text)
    date, time = text[:-1].split("T")
    y, m, d = (int(x) for x in date.split("-"))
    hh, mm, ss = time.split(":")
    s1, s2 = erfa.dtf2d("UTC", y, m, d, int(hh), int(mm), float(ss))
    assert abs((d1 - s1) + (d2 - s2)) * 86400.0 < 1e-6  # [s]
    assert abs(earth_rotation_angle(d1, d2) - erfa.era00(d1, d2)) < 1e-12


def test_deck_epoch_turns_the_earth_to_its_rotation_angle():
    """With ``initial.epoch`` the launch site's ECI position is the undated one turned about z by ERA(epoch)
    (the undated deck has ECI = ECEF at t = 0), and the Earth model's angle at t0 is ERA(epoch)."""
    spec = load_deck(resources.files("flightsim_jax") / "missions/four_stage.toml")
    epoch = EPOCHS[1]
    dated = build_mission(dataclasses.replace(spec, initial={**spec.initial, "epoch": epoch}))
    plain = build_mission(spec)
    era = earth_rotation_angle(*parse_epoch("initial.epoch", epoch))
    assert float(dated.models.earth.theta0) == pytest.approx(era, abs=1e-15)
    c, s = math.cos(era), math.sin(era)
    r = np.asarray(plain.y0.r)
    turned = np.array([c * r[0] - s * r[1], s * r[0] + c * r[1], r[2]])
    assert np.max(np.abs(np.asarray(dated.y0.r) - turned)) < 4 * np.finfo(float).eps * np.linalg.norm(r)


@pytest.mark.parametrize("text, message", [
    ("2027-03-01 14:30:00Z", "expected a UTC date"),
    ("2027-03-01T14:30:00+02:00", "give the time in UTC"),
    ("2027-03-01T14:30:00", "expected a UTC date"),
    ("2027-02-30T14:30:00Z", "not a calendar date"),
    ("2016-12-31T23:59:60Z", "leap second"),
    (20270301.0, "expected a UTC date"),
])
def test_bad_epochs_are_refused_naming_the_field(text, message, nothing_compiles):
    spec = load_deck(resources.files("flightsim_jax") / "missions/four_stage.toml")
    with pytest.raises(InputError, match=rf"^initial\.epoch: .*{message}"):
        build_mission(dataclasses.replace(spec, initial={**spec.initial, "epoch": text}))


def test_an_epoch_and_an_earth_angle_together_are_refused(nothing_compiles):
    spec = load_deck(resources.files("flightsim_jax") / "missions/four_stage.toml")
    first = spec.events[0]
    given = first.inputs.get("earth", SlotInput())
    earth = SlotInput(given.model, {**given.params, "theta0": 0.1})
    events = (dataclasses.replace(first, inputs={**first.inputs, "earth": earth}), *spec.events[1:])
    with pytest.raises(InputError, match=r"^events\[0\] \(E1\)\.earth\.theta0: .*initial\.epoch"):
        build_mission(dataclasses.replace(spec, initial={**spec.initial, "epoch": EPOCHS[0]}, events=events))


SITES = [  # (geodetic latitude, longitude [deg], inclination [deg], descending)
    (28.562, -80.577, 51.6, False),  # Cape Canaveral to the ISS plane
    (28.562, -80.577, 51.6, True),
    (34.742, -120.572, 97.5, False),  # Vandenberg, sun-synchronous (retrograde)
    (34.742, -120.572, 97.5, True),
    (5.236, -52.769, 5.236, False),  # Kourou due east: the plane of the site's own latitude
]
EARTH = EllipsoidalEarth()
SPEED = math.sqrt(3.986004418e14 / (6378137.0 + 200e3))  # circular at 200 km [m/s]


def _site(lat_deg, lon_deg):
    return planes.site_direction(EARTH, np.deg2rad(lat_deg), np.deg2rad(lon_deg), 0.0)


@pytest.mark.parametrize("lat, lon, inc, descending", SITES)
def test_launch_azimuth_matches_the_plane_by_vectors(lat, lon, inc, descending):
    """Independent computation: the plane of the RAAN :func:`plane_raan` gives at Earth angle 0.3 rad, its normal
    ``n`` (:func:`~flightsim_jax.gnc.peg.orbit_normal`), the prograde direction ``n x r`` at the site, the circular
    speed along it less the Earth's rotation ``omega x r``, resolved on the local east and north: the site lies in
    the plane (1e-15), and the azimuth equals :func:`launch_azimuth`'s to 1e-9 rad (float64 rounding of a few
    trigonometric functions, ~1e-15, so the bound is loose by design: the spherical-trigonometry and vector routes
    share nothing but the inputs)."""
    phi, lam, rho = (float(x) for x in _site(lat, lon))
    inc_r, theta = math.radians(inc), 0.3
    raan = float(planes.plane_raan(phi, lam, inc_r, theta, descending))
    n = np.asarray(orbit_normal(inc_r, raan))
    alpha = theta + lam
    r_hat = np.array([math.cos(phi) * math.cos(alpha), math.cos(phi) * math.sin(alpha), math.sin(phi)])
    assert abs(n @ r_hat) < 1e-15
    along = np.cross(n, r_hat)
    v_rel = SPEED * along - np.cross([0.0, 0.0, float(EARTH.omega)], rho / math.cos(phi) * r_hat)
    east = np.array([-math.sin(alpha), math.cos(alpha), 0.0])
    north = np.cross(r_hat, east)
    assert (north @ along > 0) != descending  # the pass is the one asked for
    want = math.atan2(v_rel @ east, v_rel @ north)
    got = float(planes.launch_azimuth(phi, inc_r, SPEED, float(EARTH.omega) * rho, descending))
    assert abs(math.remainder(got - want, 2 * math.pi)) < 1e-9


def test_pass_times_match_a_brute_force_search():
    """The day's in-plane instants of a RAAN-fixed plane from Vandenberg at a dated epoch against a brute-force
    search: the sign changes of ``n . r_site(t)`` sampled every 60 s over the day, bisected to 1e-7 s, each labelled
    by the site's argument of latitude (``cos u = r_site . node > 0``: ascending). Within 1 ms: the bisection's
    resolution and float64 rounding of ``omega t`` (~1e-11 rad, ~1e-7 s) are far below it."""
    lat, lon, inc = 34.742, -120.572, 97.5
    earth = EllipsoidalEarth(theta0=jnp.asarray(earth_rotation_angle(*parse_epoch("e", EPOCHS[1]))))
    raan = math.radians(211.0)
    got = planes.pass_times_of_deck_site(earth, lat, lon, 0.0, inc, math.degrees(raan))
    phi, lam, _ = (float(x) for x in _site(lat, lon))
    n = np.asarray(orbit_normal(math.radians(inc), raan))
    node = np.array([math.cos(raan), math.sin(raan), 0.0])
    theta0, omega = float(earth.theta0), float(earth.omega)

    def r_site(t):
        a = theta0 + omega * t + lam
        return np.array([math.cos(phi) * math.cos(a), math.cos(phi) * math.sin(a), math.sin(phi)])

    def g(t):
        return float(n @ r_site(t))

    found = []
    grid = np.arange(0.0, 86400.0 + 60.0, 60.0)
    for a, b in zip(grid[:-1], grid[1:]):
        if g(a) == 0.0 or g(a) * g(b) < 0:
            while b - a > 1e-7:
                mid = 0.5 * (a + b)
                a, b = (a, mid) if g(a) * g(mid) <= 0 else (mid, b)
            t = 0.5 * (a + b)
            if t < 86400.0:
                found.append((t, "ascending" if r_site(t) @ node > 0 else "descending"))
    assert [label for _, label in got] == [label for _, label in found] and len(got) >= 2
    assert np.max(np.abs(np.array([t for t, _ in got]) - np.array([t for t, _ in found]))) < 1e-3


def test_no_direct_ascent_below_the_latitude_is_refused():
    phi = float(_site(34.742, -120.572)[0])
    planes.check_direct_ascent("x", phi, math.radians(97.5))
    for inc in (30.0, 150.0):
        with pytest.raises(InputError, match=r"^target\.inclination_deg: inclination .* never passes over the launch"):
            planes.check_direct_ascent("target.inclination_deg", phi, math.radians(inc))


def test_geometry_runs_under_vmap_and_differentiates():
    """vmap over inclinations equals a loop; d(inertial azimuth)/d(inclination) against the derivative of
    ``asin(cos i / cos phi)``: ``-sin i / sqrt(cos^2 phi - cos^2 i)``."""
    phi = float(_site(28.562, -80.577)[0])
    incs = jnp.deg2rad(jnp.array([40.0, 51.6, 97.5]))
    batched = jax.vmap(lambda i: planes.launch_azimuth(phi, i, SPEED, 400.0))(incs)
    looped = jnp.stack([planes.launch_azimuth(phi, i, SPEED, 400.0) for i in incs])
    assert np.array_equal(np.asarray(batched), np.asarray(looped))
    i = math.radians(51.6)
    d = float(jax.grad(lambda x: planes.inertial_azimuth(phi, x))(i))
    assert d == pytest.approx(-math.sin(i) / math.sqrt(math.cos(phi) ** 2 - math.cos(i) ** 2), rel=1e-13)
    assert WGS84_OMEGA == pytest.approx(float(EARTH.omega))


def test_readme_planes_example_runs_as_printed(monkeypatch):
    """The README's block of this section, run from the repository root: the ISS plane from the Cape, ascending:
    the RAAN of the plane through the site at the epoch, the launch azimuth (44.9 deg inertial; 42.7 deg Earth-
    relative, turned north because the site's 409 m/s eastward is given), and the day's two or three passes of a
    RAAN-211 deg plane."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    text = (root / "README.md").read_text()
    section = text[text.index("## Dates, planes and launch azimuths"):]
    block = section[section.index("```python\n") + len("```python\n"):section.index("```\n", section.index("```python"))]
    monkeypatch.chdir(root)
    names = {}
    exec(compile(block, "README.md", "exec"), names)  # noqa: S102 - the README's own example
    assert 0.0 <= float(names["raan"]) < 2 * math.pi
    inertial = math.degrees(float(planes.inertial_azimuth(names["lat"], math.radians(51.6))))
    assert 44.0 < inertial < 45.0 and inertial - 3.0 < math.degrees(float(names["azimuth"])) < inertial
    assert 2 <= len(names["windows"]) <= 3 and {p for _, p in names["windows"]} == {"ascending", "descending"}


# --- the deck's [plane] section -------------------------------------------------------------------------

BUNDLED_TEXT = (resources.files("flightsim_jax") / "missions/four_stage.toml").read_text()
PLANE = '\n[plane]\ninclination_deg = 51.6\npass = "ascending"\ninsertion_speed = 7793.1\n'
"""The ISS plane on its ascending pass over the bundled deck's Cape Canaveral site."""


def _deck(initial_extra="", guidance_extra="", plane=PLANE, heading='"plane.launch_azimuth_deg"'):
    """The bundled deck with its first heading from the plane, ``initial_extra`` lines in [initial], the
    stage-2 ascent guidance (E3) given ``guidance_extra`` lines, and ``plane`` appended."""
    import tomllib

    from flightsim_jax.mission.deck import parse_deck

    text = BUNDLED_TEXT.replace("euler_deg = [0.0, 90.0, 90.0]", f"euler_deg = [0.0, 90.0, {heading}]\n{initial_extra}")
    text = text.replace('model = "ascent" ', f'{guidance_extra}\nmodel = "ascent" ', 1)
    return parse_deck(tomllib.loads(text + plane))


def test_deck_values_named_after_the_plane():
    """The launch heading and the stage-2 guidance's target plane taken from [plane] at a dated epoch: the heading
    is :func:`launch_azimuth`'s, and the guidance's plane (its ECI normal) contains the launch site at t0 on its
    ascending pass. Seen to fail: with the other pass's RAAN (a plane through the site too) the pass check fails."""
    from flightsim_jax.mission.build import dated_with_plane

    spec = _deck('epoch = "2027-03-01T14:30:00Z"', 'target_inclination_deg = "plane.inclination_deg"\n'
                 'target_raan_deg = "plane.raan_deg"')
    resolved = dated_with_plane(spec)
    program = build_mission(spec)
    earth = program.models.earth
    phi, lam, rho = (float(x) for x in _site(28.562, -80.577))
    want = math.degrees(float(planes.launch_azimuth(phi, math.radians(51.6), 7793.1, float(earth.omega) * rho)))
    assert resolved.initial["euler_deg"][2] == pytest.approx(want, abs=1e-12)
    k3 = program.layout.event_names.index("E3")
    guidance = program.table.guidance
    (ascent,) = [c for c in guidance.candidates if hasattr(c, "target_raan")]
    n = np.asarray(orbit_normal(ascent.target_inclination[k3], ascent.target_raan[k3]))
    r = np.asarray(program.y0.r)
    assert float(ascent.target_inclination[k3]) == pytest.approx(math.radians(51.6), abs=1e-15)
    r_hat = r / np.linalg.norm(r)
    assert abs(n @ r_hat) < 1e-15
    east = np.cross([0.0, 0.0, 1.0], r_hat)
    assert np.cross(r_hat, east) @ np.cross(n, r_hat) > 0.0  # prograde along the plane is northbound: ascending


@pytest.mark.parametrize("kwargs, field, message", [
    (dict(plane=PLANE + "raan_deg = 211.0\n"), r"plane\.raan_deg", "give initial.epoch"),
    (dict(plane=PLANE.replace("51.6", "20.0")), r"plane\.inclination_deg", "never passes over the launch site"),
    (dict(plane=""), r"initial\.euler_deg\[2\]", r"no \[plane\] section"),
    (dict(heading='"plane.launch_azimuth"'), r"initial\.euler_deg\[2\]", "did you mean 'plane.launch_azimuth_deg'"),
    (dict(guidance_extra='steer_plane = "plane.raan_deg"'), r"events\[2\] \(E3\)\.guidance\.steer_plane",
     "give it to a \\*_deg key"),
    (dict(plane=PLANE.replace("insertion_speed = 7793.1\n", "")), r"initial\.euler_deg\[2\]",
     "needs plane.insertion_speed"),
    (dict(plane=PLANE.replace('pass = "ascending"', 'pass = "north"')), r"plane\.pass", "expected one of"),
    (dict(plane=PLANE.replace("insertion_speed = 7793.1", "insertion_speed = 0.0")), r"plane\.insertion_speed",
     "expected a number > 0"),
    (dict(plane=PLANE.replace("51.6", "181.0")), r"plane\.inclination_deg", r"within \[0, 180\] deg"),
    (dict(plane=PLANE.replace("inclination_deg", "inclinaton_deg")), r"plane\.inclinaton_deg",
     "did you mean 'inclination_deg'"),
])
def test_bad_plane_inputs_are_refused_naming_the_field(kwargs, field, message, nothing_compiles):
    with pytest.raises(InputError, match=rf"^{field}: .*{message}"):
        build_mission(_deck(**kwargs))


def test_initial_conditions_are_not_varied_under_a_plane_heading(nothing_compiles):
    """A study may not vary the launch site while the heading takes its value from [plane] (the azimuth moves with
    the site, and the resolver's re-derivation of the initial state would keep the nominal one); other inputs
    resolve as before."""
    from flightsim_jax.studies.paths import resolve

    spec = _deck('epoch = "2027-03-01T14:30:00Z"')
    with pytest.raises(InputError, match=r"^initial\.latitude_deg: cannot be varied while initial\.euler_deg\[2\] "
                                         r"takes its value from \[plane\]"):
        resolve(spec, ["initial.latitude_deg"])
    assert resolve(spec, ["events.E1.propulsion.thrust_vac"]).paths == ("events.E1.propulsion.thrust_vac",)
