"""Ground radar tracking (issue 10, part 3): geometry against an independent computation, visibility and AOS/LOS
events against the elevation mask, measurement statistics, vmap against a loop, derivatives against central
differences, the tracking table, and bad input refused before any compile.

One small deck (``tests/data/radar_pass.toml``: a 3DOF satellite at 300 km passing two stations; four events) and
one compiled mission, shared by every test (moving a station changes leaves, not the program).

The independent geometry below is this file's own NumPy: WGS-84 geodetic -> ECEF (NIMA TR8350.2 eq. 4-14), the
ENU basis of the station from its geodetic latitude and longitude, ECI -> ECEF as a rotation by omega t about z.
"""

import copy
import os
import time
import tomllib
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax import InputError
from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.io.report import write_all
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import parse_deck
from flightsim_jax.tracking.table import tracking_table, tracking_table_numpy

DECK = Path(__file__).parent / "data" / "radar_pass.toml"
A, F, OMEGA = 6378137.0, 1.0 / 298.257223563, 7.292115e-5  # WGS-84 (NIMA TR8350.2 table 3.1)
AOS, TCA, LOS = 1, 2, 3  # event indices in the deck


def _deck():
    return tomllib.loads(DECK.read_text())


def _station_ecef(lat, lon, h):
    e2 = F * (2 - F)
    n = A / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    return np.array([(n + h) * np.cos(lat) * np.cos(lon), (n + h) * np.cos(lat) * np.sin(lon),
                     (n * (1 - e2) + h) * np.sin(lat)])


def _enu_basis(lat, lon):
    east = np.array([-np.sin(lon), np.cos(lon), 0.0])
    north = np.array([-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)])
    up = np.array([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)])
    return east, north, up


def _observe(st, r_ecef, v_ecef):
    """Range [m], azimuth [rad, 0..2pi], elevation [rad], range rate [m/s] of ECEF positions/velocities (n, 3)."""
    lat, lon = np.deg2rad(st["latitude_deg"]), np.deg2rad(st["longitude_deg"])
    rho = r_ecef - _station_ecef(lat, lon, st["height_m"])
    e, n, u = (rho @ b for b in _enu_basis(lat, lon))
    rng = np.linalg.norm(rho, axis=-1)
    return rng, np.arctan2(e, n) % (2 * np.pi), np.arcsin(u / rng), np.sum(rho * v_ecef, axis=-1) / rng


def _eci_to_ecef(t, r, v):
    """ECEF position and Earth-relative ECEF velocity of an ECI state at time t [s] (theta0 = 0)."""
    c, s = np.cos(OMEGA * t), np.sin(OMEGA * t)
    rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # ECEF <- ECI
    return rot @ r, rot @ (v - np.cross([0.0, 0.0, OMEGA], r))


@pytest.fixture(scope="module")
def mission():
    spec = parse_deck(_deck(), source=str(DECK))
    program = build_mission(spec)
    t = time.perf_counter()
    result = jax.block_until_ready(run_mission(program))
    print(f"\nradar deck: compile + run {time.perf_counter() - t:.1f} s, load {os.getloadavg()}")
    assert int(result.status) == 0 and bool(np.all(np.asarray(result.fired)))
    stations = {s["name"]: s for s in _deck()["tracking"]["stations"]}
    return spec, program, result, stations


def test_geometry_matches_independent_computation(mission):
    """Range, azimuth, elevation and range rate on the output grid against this file's own geometry, from the
    vehicle's ECEF position and Earth-relative velocity (``v_rel_ned`` turned back to ECEF with the NED basis of
    the same latitude and longitude: the round trip is exact whatever their accuracy). Required: 1e-6 relative."""
    _, program, result, stations = mission
    h = {k: np.asarray(v) for k, v in result.history.items()}
    fly = np.isfinite(h["latitude"])
    lat, lon = h["latitude"][fly], h["longitude"][fly]
    r = h["r_ecef"][fly]
    north = np.stack([-np.sin(lat) * np.cos(lon), -np.sin(lat) * np.sin(lon), np.cos(lat)], axis=1)
    east = np.stack([-np.sin(lon), np.cos(lon), np.zeros_like(lon)], axis=1)
    down = -np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=1)
    vn = h["v_rel_ned"][fly]
    v = vn[:, :1] * north + vn[:, 1:2] * east + vn[:, 2:] * down
    worst = {}
    for name, st in stations.items():
        rng, az, el, rr = _observe(st, r, v)
        got = {q: h[f"tracking.{name}.{q}"][fly] for q in ("range", "azimuth", "elevation", "range_rate")}
        d_az = np.angle(np.exp(1j * (got["azimuth"] - az)))
        worst[name] = (np.max(np.abs(got["range"] / rng - 1)), np.max(np.abs(d_az)),
                       np.max(np.abs(got["elevation"] - el)), np.max(np.abs(got["range_rate"] - rr)) / 7.7e3)
        # visibility is the elevation above the mask, exactly (no grid point lies within 1e-9 rad of it)
        above = el > np.deg2rad(st["mask_deg"])
        assert np.min(np.abs(el - np.deg2rad(st["mask_deg"]))) > 1e-9
        np.testing.assert_array_equal(h[f"tracking.{name}.visible"][fly], above.astype(float))
        assert 50 < above.sum() < above.size  # the station sees part of the arc, not all of it
    print("worst: range rel, az [rad], el [rad], range rate / 7.7 km/s:", worst)
    # measured: range 2.2e-15 relative, azimuth 8.9e-16 rad, elevation 1.7e-15 rad, range rate 1.1e-15 of 7.7 km/s
    for name, errs in worst.items():
        assert max(errs) < 6e-15, (name, errs)


def test_aos_tca_los_events_against_independent_geometry(mission):
    """At the logged event states: the independent elevation of KWAJ equals its mask at AOS and LOS, and its
    range rate is zero at TCA, to the event tolerance (the event time is bisected to 1e-12 s; the elevation moves
    at under 1e-2 rad/s there); AOS rising, LOS falling."""
    _, program, result, stations = mission
    st = stations["KWAJ"]
    mask = np.deg2rad(st["mask_deg"])
    log = jax.device_get(result.log)
    slot = {int(i): k for k, i in enumerate(np.asarray(log.index)) if i >= 0}
    obs = {}
    for ev in (AOS, TCA, LOS):
        t = float(log.time[slot[ev]])
        r, v = _eci_to_ecef(t, np.asarray(log.minus.r[slot[ev]]), np.asarray(log.minus.v[slot[ev]]))
        obs[ev] = [float(x[0]) for x in _observe(st, r[None], v[None])]
    e_aos, e_los, rr_tca = obs[AOS][2] - mask, obs[LOS][2] - mask, obs[TCA][3]
    print(f"AOS el - mask {e_aos:.2e} rad, LOS {e_los:.2e} rad, TCA range rate {rr_tca:.2e} m/s")
    # measured: |el - mask| 1.4e-17 / 2.9e-16 rad, TCA range rate 6.1e-11 m/s (the event tolerance: 1e-12 s of
    # bisection at ~5e-3 rad/s of elevation rate and ~60 m/s^2 of range acceleration)
    assert abs(e_aos) < 1e-15 and abs(e_los) < 1e-15
    assert abs(rr_tca) < 2e-10
    # direction: the grid's visibility flips from 0 to 1 across AOS and from 1 to 0 across LOS
    grid, vis = np.asarray(result.grid), np.asarray(result.history["tracking.KWAJ.visible"])
    t_aos, t_los = (float(result.event_time[k]) for k in (AOS, LOS))
    assert np.all(vis[grid < t_aos] == 0) and np.all(vis[(grid > t_aos) & (grid < t_los)] == 1)


def test_measured_statistics(mission):
    """Measured = true + bias + white noise with the configured statistics: per station and quantity the residual's
    mean within 4 sigma / sqrt(N) of the bias and its standard deviation within 4 / sqrt(2 N) of sigma (N visible
    samples; 4-sigma bounds of the sampling distribution), pooled over all eight the standardised residuals' mean
    and spread likewise; nan exactly where not visible; a new key gives a new realisation, the same key the same."""
    _, program, result, stations = mission
    table = tracking_table_numpy(program, result)
    pooled = []
    for name, st in stations.items():
        tab = {k: np.asarray(v) for k, v in table[name].items()}
        seen = tab["visible"] == 1
        for q in ("range", "azimuth", "elevation", "range_rate"):
            deg = q in ("azimuth", "elevation")
            bias = st.get(f"{q}_bias_deg" if deg else f"{q}_bias", 0.0)
            sigma = st.get(f"{q}_sigma_deg" if deg else f"{q}_sigma", 0.0)
            bias, sigma = (np.deg2rad(bias), np.deg2rad(sigma)) if deg else (bias, sigma)
            assert np.all(np.isnan(tab[f"measured_{q}"][~seen])) and np.all(np.isfinite(tab[f"measured_{q}"][seen]))
            res = tab[f"measured_{q}"][seen] - tab[q][seen]
            if q == "azimuth":
                res = np.angle(np.exp(1j * res))
            n = res.size
            assert abs(res.mean() - bias) < 4 * sigma / np.sqrt(n), (name, q, res.mean(), bias)
            assert abs(res.std(ddof=1) / sigma - 1) < 4 / np.sqrt(2 * n), (name, q, res.std(ddof=1), sigma)
            pooled.append((res - bias) / sigma)
    z = np.concatenate(pooled)
    print(f"pooled standardised residuals: N {z.size}, mean {z.mean():.3f}, std {z.std(ddof=1):.3f}")
    assert abs(z.mean()) < 4 / np.sqrt(z.size) and abs(z.std(ddof=1) - 1) < 4 / np.sqrt(2 * z.size)
    # independent draws across quantities and stations: no pair of standardised series correlates beyond 4 sigma
    k = min(len(p) for p in pooled)
    corr = np.corrcoef(np.stack([p[:k] for p in pooled]))
    assert np.max(np.abs(corr - np.eye(len(pooled)))) < 4 / np.sqrt(k)
    again = tracking_table_numpy(program, result)
    other = tracking_table_numpy(eqx.tree_at(lambda p: p.key, program, jnp.asarray([0, 7], jnp.uint32)), result)
    m0, m1, m2 = (np.asarray(t["KWAJ"]["measured_range"]) for t in (table, again, other))
    seen = np.isfinite(m0)
    np.testing.assert_array_equal(m0[seen], m1[seen])
    assert np.all(m0[seen] != m2[seen])


# --- vmap and derivatives -------------------------------------------------------------------------------------

H = np.array([1e-6, 1e-6, 1.0, 1e-6])  # central-difference steps: KWAJ latitude [rad], longitude [rad], height [m],
# mask [rad]


def _with_station(program, theta):
    """``program`` with KWAJ (station 0) at latitude, longitude [rad], height [m] and mask [rad] ``theta``."""
    trk = program.models.tracking
    new = (trk.latitude.at[0].set(theta[0]), trk.longitude.at[0].set(theta[1]), trk.height.at[0].set(theta[2]),
           trk.mask.at[0].set(theta[3]))
    return eqx.tree_at(lambda p: (p.models.tracking.latitude, p.models.tracking.longitude, p.models.tracking.height,
                                  p.models.tracking.mask), program, new)


def _theta0(program):
    trk = program.models.tracking
    return jnp.stack([trk.latitude[0], trk.longitude[0], trk.height[0], trk.mask[0]])


def test_vmap_equals_loop(mission):
    """The tracking table vmapped over three programs (each its own key, KWAJ range bias and noise, as Monte Carlo
    samples are) against each program alone. (The tracking model's own vmap and gradient checks are the shared
    registry's, ``tests/test_models.py``; a vmapped mission over station variants was measured equal to the loop
    to 2.2e-15 in the event times, but costs a second compile of the mission, ~60 s on the loaded CI machine.)"""
    _, program, result, _ = mission
    trk = program.models.tracking
    programs = [eqx.tree_at(lambda p: (p.key, p.models.tracking.range_bias, p.models.tracking.range_sigma), program,
                            (jnp.asarray([0, i], jnp.uint32), trk.range_bias.at[0].add(3.0 * i),
                             trk.range_sigma.at[0].multiply(1.0 + i)))
                for i in range(3)]
    keys, radars = (jax.tree.map(lambda *xs: jnp.stack(xs), *parts) for parts in zip(
        *((p.key, p.models.tracking) for p in programs)))

    def table(key, radar):  # the program with this key and these stations
        return tracking_table(eqx.tree_at(lambda p: (p.key, p.models.tracking), program, (key, radar)), result)

    got = eqx.filter_jit(jax.vmap(table))(keys, radars)
    keep = np.asarray(result.grid) <= float(result.t_final)
    for i, p in enumerate(programs):
        want = tracking_table_numpy(p, result)  # the compiled table of write_all, one program at a time
        for name in want:
            for col, v in want[name].items():
                np.testing.assert_array_equal(np.asarray(got[name][col][i])[keep], v, err_msg=f"{name}.{col}")
    m = np.asarray(got["KWAJ"]["measured_range"])
    seen = np.isfinite(m[0])
    assert np.all(m[0][seen] != m[1][seen]) and np.all(m[1][seen] != m[2][seen])  # the members differ


def test_aos_time_derivative_matches_central_differences(mission):
    """d(AOS time)/d(KWAJ latitude, longitude, height, mask) from the library's gradients of the tracking model at
    the logged AOS state, by the implicit function theorem at the root of g = elevation margin (the executive's
    event-time derivative): dt/dp = -(dg/dp) / (grad_r g . v_ecef), against central differences of the AOS time of
    the whole mission flown with the station moved (the station does not move the trajectory, so the differences
    see the same steps; their error is the 1e-12 s event resolution over 2h, and O(h^2))."""
    _, program, result, _ = mission
    log = jax.device_get(result.log)
    k = int(np.argmax(np.asarray(log.index) == AOS))
    r, v = _eci_to_ecef(float(log.time[k]), np.asarray(log.minus.r[k]), np.asarray(log.minus.v[k]))

    def margin(theta, r_ecef):
        radar = _with_station(program, theta).models.tracking
        return radar(r_ecef, jnp.asarray(v), program.models.earth)["KWAJ"].elevation_margin

    dg_dp, dg_dr = eqx.filter_jit(jax.grad(margin, argnums=(0, 1)))(_theta0(program), jnp.asarray(r))
    ad = -np.asarray(dg_dp) / float(np.dot(np.asarray(dg_dr), v))
    fd = np.zeros(4)
    for j in range(4):
        step = jnp.zeros(4).at[j].set(H[j])
        t_pm = [float(run_mission(_with_station(program, _theta0(program) + sgn * step)).event_time[AOS])
                for sgn in (1.0, -1.0)]
        fd[j] = (t_pm[0] - t_pm[1]) / (2 * H[j])
    rel = np.abs(ad - fd) / np.abs(fd)
    print(f"dt_AOS/d(lat, lon, h, mask): AD {ad}, FD {fd}, relative difference {rel}")
    # measured: 1.3e-9, 7.3e-10, 5.8e-10, 6.1e-10
    assert np.all(rel < 4e-9), rel


def test_tracking_table_written(mission, tmp_path):
    """``write_all`` (what ``flightsim run --out`` calls) writes one tracking table per station: its columns, rows up
    to the end of flight, degrees for angles, measured nan where not visible."""
    _, program, result, _ = mission
    files = write_all(tmp_path, program, result, figures=False)
    names = {f.name for f in files}
    assert {"tracking_KWAJ.csv", "tracking_GUAM.csv"} <= names
    rows = np.genfromtxt(tmp_path / "tracking_KWAJ.csv", delimiter=",", names=True)
    assert rows.dtype.names == ("time_s", "visible", "range_m", "azimuth_deg", "elevation_deg", "range_rate_m_s",
                                "measured_range_m", "measured_azimuth_deg", "measured_elevation_deg",
                                "measured_range_rate_m_s")
    grid = np.asarray(result.grid)
    n = int(np.sum(grid <= float(result.t_final)))
    assert rows.size == n
    np.testing.assert_array_equal(rows["elevation_deg"],
                                  np.rad2deg(np.asarray(result.history["tracking.KWAJ.elevation"])[:n]))
    assert np.all(np.isnan(rows["measured_range_m"][rows["visible"] == 0]))


# --- bad input: refused with the deck field named, before any compile ---------------------------------------


def _refused(nothing_compiles, change, field):
    data = copy.deepcopy(_deck())
    change(data)
    with pytest.raises(InputError) as info:
        build_mission(parse_deck(data))
    assert field in str(info.value), str(info.value)


def _station(key, value, i=0):
    def change(data):
        data["tracking"]["stations"][i][key] = value

    return change


@pytest.mark.parametrize("key,value,field", [
    ("height_m", -1001.0, "tracking.stations[0] (KWAJ).height_m"),
    ("latitude_deg", 90.5, "tracking.stations[0] (KWAJ).latitude_deg"),
    ("latitude_deg", -91.0, "tracking.stations[0] (KWAJ).latitude_deg"),
    ("mask_deg", 90.01, "tracking.stations[0] (KWAJ).mask_deg"),
    ("mask_deg", -95.0, "tracking.stations[0] (KWAJ).mask_deg"),
    ("range_sigma", -1.0, "tracking.stations[0] (KWAJ).range_sigma"),
    ("azimuth_sigma_deg", -1e-3, "tracking.stations[0] (KWAJ).azimuth_sigma_deg"),
    ("period", 0.0, "tracking.stations[0] (KWAJ).period"),
    ("period", -0.5, "tracking.stations[0] (KWAJ).period"),
    ("period", 0.3, "tracking.stations[0] (KWAJ).period"),  # output.dt = 2 s is no whole number of 0.3 s periods
    ("name", "GUAM", "tracking.stations[1].name"),  # a duplicate: the second one named
    ("rng_sigma", 1.0, "tracking.stations[0].rng_sigma"),  # unknown key
])
def test_bad_station_refused(nothing_compiles, key, value, field):
    _refused(nothing_compiles, _station(key, value), field)


def test_station_just_above_the_limit_accepted(nothing_compiles):
    """The refusals are about the bad values: a station 999 m below the ellipsoid and a 90 deg mask build."""
    data = copy.deepcopy(_deck())
    data["tracking"]["stations"][0]["height_m"] = -999.0
    data["tracking"]["stations"][1]["mask_deg"] = 90.0
    program = build_mission(parse_deck(data))
    np.testing.assert_allclose(np.asarray(program.models.tracking.height), [-999.0, 120.0])


def test_unknown_station_in_criterion_refused(nothing_compiles):
    def change(data):
        data["events"][1]["criteria"][0]["quantity"] = "tracking.KWJA.elevation_margin"

    _refused(nothing_compiles, change, "events[1] (AOS).criteria[0].quantity")


def test_tracking_inputs_at_an_event_refused(nothing_compiles):
    def change(data):
        data["events"][2]["inputs"] = {"tracking": {"model": "ground_radar"}}

    _refused(nothing_compiles, change, "events[2] (TCA).tracking")
