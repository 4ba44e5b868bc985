"""Output processing: the event table, CSV logs, JSON summary and figures of a mission run.

Everything here works on NumPy copies of a :class:`MissionResult` (one trajectory, not a batch).
Units in files: SI, angles in degrees, altitudes in km where the column name says so. Apsis altitudes
(``apoapsis_altitude``, ``periapsis_altitude``, ``h_a``/``h_p``) are apsis radii less the Earth model's
``reference_radius()`` (the WGS-84 equatorial radius), not geodetic heights.
"""

import csv
import json
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .._math.quaternion import euler321_from_quat, quat_conjugate, quat_multiply, rotation_angle
from ..environment.earth import q_ecef_ned, q_eci_ecef
from ..executive.trajectory import STATUS, SUMMARY

_STATE_COLUMNS = ("r_x", "r_y", "r_z", "v_x", "v_y", "v_z", "q0", "q1", "q2", "q3", "w_x", "w_y", "w_z", "m")
_ELEMENTS = ("semi_major_axis", "eccentricity", "inclination", "apoapsis_altitude", "periapsis_altitude")


def _state_row(state, i):
    return np.concatenate([state.r[i], state.v[i], state.q[i], state.w[i], [state.m[i]]])


def event_rows(program, result) -> list[dict]:
    """One dict per event that fired, in firing order: name, class, time, t⁻/t⁺ summaries."""
    res = jax.device_get(result)
    lay = program.layout
    rows = []
    for slot, idx in enumerate(np.asarray(res.log.index)):
        if idx < 0:
            continue
        minus = {k: float(np.asarray(v)[slot]) for k, v in res.log.summary_minus.items()}
        plus = {k: float(np.asarray(v)[slot]) for k, v in res.log.summary_plus.items()}
        rows.append({"slot": slot, "index": int(idx), "name": lay.event_names[idx], "class": lay.event_classes[idx],
                     "time": float(res.log.time[slot]), "minus": minus, "plus": plus})
    return rows


def in_orbit(summary) -> bool:
    """Whether elements are worth printing: a closed orbit with periapsis above the ground."""
    return summary["eccentricity"] < 1.0 and summary["periapsis_altitude"] > 0.0


def format_event_table(program, result) -> str:
    """The event table: event, class, time, altitude, speed, mass, flight-path angle, and orbital elements
    (apoapsis/periapsis altitude, inclination) where in orbit, all at t⁺ (t⁻ for the last event)."""
    head = (f"{'event':<12}{'class':<19}{'t [s]':>11}{'alt [km]':>11}{'v_inertial [m/s]':>17}{'mass [kg]':>12}"
            f"{'fpa [deg]':>10}{'h_a [km]':>11}{'h_p [km]':>11}{'incl [deg]':>11}")
    lines = [head, "-" * len(head)]
    rows = event_rows(program, result)
    for i, r in enumerate(rows):
        s = r["minus"] if i == len(rows) - 1 else r["plus"]
        orbit = (f"{s['apoapsis_altitude'] / 1e3:>11.2f}{s['periapsis_altitude'] / 1e3:>11.2f}"
                 f"{np.rad2deg(s['inclination']):>11.3f}") if in_orbit(s) else f"{'':>33}"
        lines.append(f"{r['name']:<12}{r['class']:<19}{r['time']:>11.3f}{s['altitude'] / 1e3:>11.3f}"
                     f"{s['inertial_speed']:>17.2f}{s['mass']:>12.1f}{np.rad2deg(s['flight_path_angle']):>10.3f}"
                     + orbit)
    status = int(np.asarray(result.status))
    lines.append(f"status: {STATUS[status]}")
    lines.append("h_a, h_p: apsis radii less the Earth model's reference radius (the equatorial radius for WGS-84)")
    return "\n".join(lines)


def write_event_log(path, program, result) -> None:
    """CSV: one row per fired event and side (t⁻, t⁺) with the full state and the summary quantities."""
    res = jax.device_get(result)
    rows = event_rows(program, res)
    summary_keys = list(rows[0]["plus"]) if rows else []
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["event", "class", "side", "time_s", *_STATE_COLUMNS, *summary_keys])
        for i, r in enumerate(rows):
            sides = [("t-", res.log.minus, r["minus"])] if r["slot"] > 0 else []
            if i < len(rows) - 1 or r["slot"] == 0:
                sides.append(("t+", res.log.plus, r["plus"]))
            for side, states, summ in sides:
                w.writerow([r["name"], r["class"], side, repr(r["time"]),
                            *map(repr, _state_row(states, r["slot"]).tolist()), *(repr(summ[k]) for k in summary_keys)])


def write_history(path, program, result) -> None:
    """CSV: the time history on the output grid (rows up to the end of flight)."""
    res = jax.device_get(result)
    grid = np.asarray(res.grid)
    keep = grid <= float(res.t_final)
    cols, header = [grid[keep]], ["time_s"]
    for name in program.layout.output_names:
        v = np.asarray(res.history[name])[keep]
        if v.ndim == 1:
            cols.append(v)
            header.append(name)
        else:
            for j in range(v.shape[1]):
                cols.append(v[:, j])
                header.append(f"{name}[{j}]")
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in np.stack(cols, axis=1):
            w.writerow([repr(float(x)) for x in row])


def summary(program, result) -> dict:
    """Machine-readable summary: status, final state, orbital elements at each event."""
    res = jax.device_get(result)
    rows = event_rows(program, res)
    y = res.y_final
    return {
        "status": STATUS[int(res.status)],
        "status_code": int(res.status),
        "t_final_s": float(res.t_final),
        "final_state": {"r_eci_m": np.asarray(y.r).tolist(), "v_eci_m_s": np.asarray(y.v).tolist(),
                        "q_eci_body": np.asarray(y.q).tolist(), "w_body_rad_s": np.asarray(y.w).tolist(),
                        "mass_kg": float(y.m)},
        "events": [{"name": r["name"], "class": r["class"], "time_s": r["time"],
                    "elements_plus": {k: r["plus"][k] for k in _ELEMENTS},
                    "elements_minus": {k: r["minus"][k] for k in _ELEMENTS},
                    "mass_minus_kg": r["minus"]["mass"], "mass_plus_kg": r["plus"]["mass"]} for r in rows],
        "not_fired": [n for n, f in zip(program.layout.event_names, np.asarray(res.fired)) if not f],
        "apsis_altitude_reference_radius_m": float(program.models.earth.reference_radius()),
    }


G0 = 9.80665
"""Standard gravity [m/s^2]: the figures' accelerations in g."""


def _output(name, column=None):
    """A figure quantity read as it is from one output (``column``: one component of a vector output)."""
    return (name,), (lambda q, t, earth: q[name]) if column is None else (lambda q, t, earth: q[name][:, column])


def _geodetic(earth, r_ecef):
    return jax.device_get(jax.vmap(earth.geodetic_from_ecef)(jnp.asarray(r_ecef)))


def _pitch(q, t, earth):
    """Pitch [rad] of the acting attitude ``q_eci_body`` above the local geodetic horizontal: the 3-2-1 Euler pitch
    relative to NED, as the vector field's ``euler_ned``."""
    def one(ti, lat, lon, q_eci_body):
        q_eci_ned = quat_multiply(q_eci_ecef(earth, ti), q_ecef_ned(lat, lon))
        return euler321_from_quat(quat_multiply(quat_conjugate(q_eci_ned), q_eci_body))[1]

    return jax.device_get(jax.vmap(one)(jnp.asarray(t), q["latitude"], q["longitude"], q["q_eci_body"]))


def _flight_path_angle(v_rel_ned):
    """Earth-relative flight-path angle [rad] above the local geodetic horizontal, from the NED velocity."""
    speed = np.linalg.norm(v_rel_ned, axis=1)
    return np.arcsin(np.clip(-v_rel_ned[:, 2] / np.maximum(speed, 1e-12), -1.0, 1.0))


FIGURE_SOURCES = (
    ("latitude", (_output("latitude"), (("r_ecef",), lambda q, t, earth: _geodetic(earth, q["r_ecef"]).latitude))),
    ("longitude", (_output("longitude"), (("r_ecef",), lambda q, t, earth: _geodetic(earth, q["r_ecef"]).longitude))),
    ("altitude", (_output("altitude"), (("r_ecef",), lambda q, t, earth: _geodetic(earth, q["r_ecef"]).altitude))),
    ("inertial_speed", (_output("inertial_speed"),)),
    ("earth_relative_speed", (_output("earth_relative_speed"),
                              (("v_rel_ned",), lambda q, t, earth: np.linalg.norm(q["v_rel_ned"], axis=1)))),
    ("flight_path_angle", (_output("flight_path_angle"),
                           (("v_rel_ned",), lambda q, t, earth: _flight_path_angle(q["v_rel_ned"])))),
    ("mass", (_output("mass"), _output("mass.mass"))),
    ("dynamic_pressure", (_output("dynamic_pressure"), _output("air.dynamic_pressure"))),
    ("axial_acceleration", (_output("specific_force_body", 0),
                            (("propulsion.force_body", "aerodynamics.force_body", "mass"), lambda q, t, earth:
                             (q["propulsion.force_body"][:, 0] + q["aerodynamics.force_body"][:, 0]) / q["mass"]))),
    ("pitch", (_output("euler_ned", 1), (("q_eci_body", "latitude", "longitude"), _pitch))),
)
"""Where the figures get each quantity on the output grid (SI: m, m/s, kg, Pa, m/s^2, rad): ``(name, ((needed names,
f(q, t, earth)), ...))``, the first way whose names are all at hand (the deck's outputs, or the figure quantities found
before) wins. Every way is the
library's own definition of the quantity: the geodetic position from ``r_ecef`` by the Earth model's
``geodetic_from_ecef``, the Earth-relative speed and flight-path angle from the NED velocity ``v_rel_ned``, the axial
acceleration (the specific force along body x, what an axial accelerometer senses [m/s^2]) from the thrust and
aerodynamic forces, the pitch from the acting attitude ``q_eci_body`` as the vector field's ``euler_ned``. The Earth
model is the first event's (``program.models.earth``)."""


class _Flight:
    """The flight as the figures see it: each of :data:`FIGURE_SOURCES` on the output grid up to the end of flight,
    merged with its t⁻/t⁺ values at the events where the event log holds it (the :data:`SUMMARY` quantities: exact
    values at burn-outs and jettisons, which a coarse grid steps over, and the only values when the deck logs none)."""

    def __init__(self, program, res):
        self.rows = event_rows(program, res)
        self.status = int(res.status)
        self.t_final = float(res.t_final)
        grid = np.asarray(res.grid)
        keep = grid <= self.t_final
        self.t = grid[keep]
        q = {k: np.asarray(v)[keep] for k, v in res.history.items()}
        self.grid, self.missing = {}, {}
        for name, ways in FIGURE_SOURCES:
            for needs, f in ways:
                if all(n in self.grid or n in q for n in needs):
                    self.grid[name] = np.asarray(f({**q, **self.grid}, self.t, program.models.earth), float)
                    break
            else:
                self.missing[name] = " or ".join(" + ".join(f"'{n}'" for n in needs) for needs, _ in ways)

    def series(self, names, t0=-np.inf, t1=np.inf):
        """``(t [s] (n,), values [SI] (len(names), n), on_grid)`` of the quantities ``names`` within ``[t0, t1]``
        where all of them have finite values, or None where there are none: the output grid's points where all are
        on it (``on_grid``), and the events' t⁻/t⁺ points where all are :data:`SUMMARY` quantities."""
        on_grid = all(n in self.grid for n in names)
        t = [self.t] if on_grid else []
        v = [np.stack([self.grid[n] for n in names])] if on_grid else []
        if all(n in SUMMARY for n in names):
            for r in self.rows:
                for side in (["minus"] if r["slot"] > 0 else []) + ["plus"]:
                    t.append(np.array([r["time"]]))
                    v.append(np.array([[r[side][n]] for n in names]))
        if not t:
            return None
        t, v = np.concatenate(t), np.concatenate(v, axis=1)
        order = np.argsort(t, kind="stable")  # a grid point at an event's time is its t⁻ state: first
        t, v = t[order], v[:, order]
        inside = (t >= t0) & (t <= t1) & np.all(np.isfinite(v), axis=0)
        return (t[inside], v[:, inside], on_grid) if inside.any() else None

    def why(self, names):
        """Why ``names`` have no common values: the outputs that would give each one missing."""
        missing = [n for n in names if n in self.missing]
        return ("; ".join(f"{n}: not among the deck's outputs (log {self.missing[n]})" for n in missing) if missing
                else f"{' and '.join(names)}: no values here")


def ascent_window(rows, t_final, m_final):
    """``(start, end)`` [s] of the powered ascent from the event log (``rows``: :func:`event_rows`, the first event
    always among them): from the first event (liftoff) to the end of the last burning phase before the first long
    coast, or ``(start, None)`` when no phase burns.

    A phase (from one event's t⁺ to the next one's t⁻, or to ``t_final`` with mass ``m_final`` [kg] where the flight
    stopped between events) burns where its mass falls: the propellant flow is the only mass rate, and jettisons
    and ``delta_mass`` act at the events, between phases, so this needs neither thrust among the outputs nor a grid
    fine enough to catch a short burn. Consecutive phases of one kind (split by events during a burn or a coast) are
    one burn or coast. A coast is long where it outlasts the flight before it: a staging coast lasts seconds
    against minutes of powered flight, a parking-orbit or ballistic coast outlasts the ascent (the bundled mission:
    the ascent ends at E5, 469 s, the parking-orbit coast lasts 1500 s)."""
    times = [r["time"] for r in rows]
    phases = [(times[j], times[j + 1], rows[j]["plus"]["mass"] > rows[j + 1]["minus"]["mass"])
              for j in range(len(rows) - 1)]
    if t_final > times[-1]:
        phases.append((times[-1], t_final, rows[-1]["plus"]["mass"] > m_final))
    segments = []
    for a, b, burning in phases:
        if segments and segments[-1][2] == burning:
            segments[-1] = (segments[-1][0], b, burning)
        else:
            segments.append((a, b, burning))
    start, end = times[0], None
    for a, b, burning in segments:
        if burning:
            end = b
        elif end is not None and b - a > a - start:
            break
    return start, end


def downrange(earth, latitude0, longitude0, latitude, longitude):
    """Surface distance [m] of ground points (geodetic ``latitude``, ``longitude`` [rad], arrays) from the point
    ``(latitude0, longitude0)``: the angle between the two points' ECEF radii on the Earth model's surface times the
    radius there (an arc on the sphere through the launch site, not the ellipsoid's geodesic)."""
    ground = jax.device_get(jax.vmap(lambda la, lo: earth.ecef_from_geodetic(la, lo, 0.0))(
        jnp.asarray(latitude, float), jnp.asarray(longitude, float)))
    r0 = np.asarray(earth.ecef_from_geodetic(latitude0, longitude0, 0.0))
    return np.linalg.norm(r0) * np.arctan2(np.linalg.norm(np.cross(r0, ground), axis=1), ground @ r0)


def _clusters(positions, span, gap=0.015):
    """Indices of increasing ``positions`` in groups, each position within ``gap * span`` of its group's first: the
    marks that share one label, so that the labels of a cluster (the ascent's events on a 55 000 s axis) do not print
    over each other."""
    groups = []
    for i, x in enumerate(positions):
        if groups and x - positions[groups[-1][0]] <= gap * span:
            groups[-1].append(i)
        else:
            groups.append([i])
    return groups


def _cluster_label(names):
    return ", ".join(names) if len(names) <= 3 else f"{names[0]}…{names[-1]}"


def _event_lines(ax, rows, t0, t1, label=True):
    """Thin grey vertical lines at the events within ``[t0, t1]`` [s], with their names near the top of the axes
    (one label per :func:`_clusters` group: ``E1…E5``)."""
    inside = [r for r in rows if t0 <= r["time"] <= t1]
    for r in inside:
        ax.axvline(r["time"], color="0.7", lw=0.6, zorder=0)
    if label:
        for group in _clusters([r["time"] for r in inside], t1 - t0):
            ax.text(inside[group[0]]["time"], 0.97, _cluster_label([inside[i]["name"] for i in group]),
                    transform=ax.get_xaxis_transform(), rotation=90, va="top", ha="right", fontsize=6, color="0.35")


def _note(ax, text):
    ax.text(0.5, 0.5, textwrap.fill(text, 48), transform=ax.transAxes, ha="center", va="center", fontsize=7,
            color="0.3")


def _time_panel(ax, flight, curves, ylabel, t0, t1, dots=False):
    """Plot ``curves`` (``(name, scale, legend label)``) against time over ``[t0, t1]`` on ``ax``: lines through the
    output grid (and the events; ``dots``: with a dot at each point, where the grid is coarse on the axis), markers
    where only the events give values; a note in place of each curve the flight has no values of."""
    notes, legend = [], len(curves) > 1
    for name, scale, label in curves:
        s = flight.series((name,), t0, t1)
        if s is None:
            notes.append(flight.why((name,)))
            continue
        t, (v,), on_grid = s
        legend |= not on_grid
        ax.plot(t, v * scale, (".-" if dots else "-") if on_grid else "o", ms=3,
                label=(label or name) + ("" if on_grid else " (at the events only)"))
    if notes:
        _note(ax, "\n".join(notes))
    if legend and len(notes) < len(curves):
        ax.legend(fontsize=7, loc="best")
    ax.set_ylabel(ylabel)
    ax.set_xlim(t0, t1)
    ax.grid(True, alpha=0.3)


def _title(program, flight, what):
    names = program.layout.event_names
    status = "" if flight.status == 0 else f" — {STATUS[flight.status]}"
    return f"{names[0]} … {names[-1]}: {what}{status}"


def write_figures(out_dir, program, result) -> list[Path]:
    """PNG figures: altitude, speed, mass and dynamic pressure against time (``time_history.png``); the powered
    ascent (``ascent.png``, :func:`ascent_window`): altitude against downrange, and speed, dynamic pressure, axial
    acceleration and pitch against time on the ascent's own time axis (on the bundled mission's 55 000 s axis the
    ascent is a sliver); the ground track; with the :data:`GNC_QUANTITIES` logged (a 6DOF flight with autopilot and
    navigation), attitude error, gimbal angles, angle of attack and navigation error (``gnc.png``). Events are thin
    grey lines with their names on every time axis.

    Each quantity comes from the deck's outputs or is computed from them (:data:`FIGURE_SOURCES`), merged with its
    values at the events (:class:`_Flight`); a panel whose quantity the flight does not give says so in its place,
    so every figure is written whatever the deck logs. Needs the ``plot`` extra (matplotlib); returns the files
    written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = jax.device_get(result)
    flight = _Flight(program, res)
    out_dir = Path(out_dir)
    files = [_time_history_figure(out_dir, program, flight, plt),
             _ascent_figure(out_dir, program, flight, float(res.y_final.m), plt),
             _ground_track_figure(out_dir, program, flight, plt)]
    if all(k in res.history for k in GNC_QUANTITIES):
        grid = np.asarray(res.grid)
        files.append(_gnc_figure(out_dir, program, res, flight.rows, grid <= float(res.t_final), plt))
    return files


def _save(fig, path, plt):
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _time_history_figure(out_dir, program, flight, plt):
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    t0 = flight.rows[0]["time"]  # the first event (slot 0 always fires)
    t1 = max(flight.t_final, t0 + 1e-9)
    for k, (ax, (curves, ylabel)) in enumerate(zip(axes.flat, [
            ([("altitude", 1e-3, None)], "altitude [km]"),
            ([("inertial_speed", 1.0, "inertial"), ("earth_relative_speed", 1.0, "Earth-relative")], "speed [m/s]"),
            ([("mass", 1e-3, None)], "mass [t]"),
            ([("dynamic_pressure", 1e-3, None)], "dynamic pressure [kPa]")])):
        _time_panel(ax, flight, curves, ylabel, t0, t1)
        _event_lines(ax, flight.rows, t0, t1, label=k < 2)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(_title(program, flight, "time histories"))
    fig.tight_layout()
    return _save(fig, out_dir / "time_history.png", plt)


def _ascent_figure(out_dir, program, flight, m_final, plt):
    """Altitude against downrange (events marked), and speed, dynamic pressure, axial acceleration [g] and pitch
    (with the Earth-relative flight-path angle: their difference is the angle of attack in the pitch plane, in
    still air) against time, over :func:`ascent_window`; the whole flight where no phase burns. A dot marks every
    point: the event log gives the summary quantities at each burn-out, but the axial acceleration and the pitch
    are on the output grid alone (every 20 s on the bundled deck), so a burn-out's peak acceleration shows as the
    last grid point before it."""
    start, end = ascent_window(flight.rows, flight.t_final, m_final)
    if end is None:
        end, what = max(flight.t_final, start + 1e-9), "no phase burns propellant: the whole flight"
    else:
        last = next((r["name"] for r in flight.rows if r["time"] == end), "the end of flight")
        what = f"powered ascent, {flight.rows[0]['name']} to {last} ({start:.0f} … {end:.0f} s)"
    fig = plt.figure(figsize=(11, 10))
    grid = fig.add_gridspec(3, 2)
    ax = fig.add_subplot(grid[0, :])
    where = ("latitude", "longitude", "altitude")
    track = flight.series(where, start, end)
    if track is None:
        _note(ax, "altitude against downrange: " + flight.why(where))
    else:
        _, (lat, lon, alt), on_grid = track
        earth = program.models.earth
        ax.plot(downrange(earth, lat[0], lon[0], lat, lon) * 1e-3, alt * 1e-3, ".-" if on_grid else "o", ms=3)
        # the events at t⁺, the last one (the burn-out that ends the ascent) at t⁻
        marks = [(r["name"], r["plus"] if r["time"] < end else r["minus"]) for r in flight.rows
                 if start <= r["time"] <= end]
        x = downrange(earth, lat[0], lon[0], [m["latitude"] for _, m in marks], [m["longitude"] for _, m in marks])
        ax.plot(x * 1e-3, [m["altitude"] * 1e-3 for _, m in marks], "k.", ms=5)
        for group in _clusters(x, x[-1] - x[0]):
            ax.annotate(_cluster_label([marks[i][0] for i in group]),
                        (x[group[0]] * 1e-3, marks[group[0]][1]["altitude"] * 1e-3), textcoords="offset points",
                        xytext=(3, -9), fontsize=7)
        ax.set_xlabel("downrange from the launch site [km]")
    ax.set_ylabel("altitude [km]")
    ax.grid(True, alpha=0.3)
    panels = [([("inertial_speed", 1.0, "inertial"), ("earth_relative_speed", 1.0, "Earth-relative")], "speed [m/s]"),
              ([("dynamic_pressure", 1e-3, None)], "dynamic pressure [kPa]"),
              ([("axial_acceleration", 1.0 / G0, None)], "axial acceleration [g]"),
              ([("pitch", 180.0 / np.pi, "pitch"), ("flight_path_angle", 180.0 / np.pi, "flight-path angle")],
               "pitch, flight-path angle [deg]")]
    for k, (curves, ylabel) in enumerate(panels):
        ax = fig.add_subplot(grid[1 + k // 2, k % 2])
        _time_panel(ax, flight, curves, ylabel, start, end, dots=True)
        _event_lines(ax, flight.rows, start, end, label=k < 2)
        if k >= 2:
            ax.set_xlabel("time [s]")
    fig.suptitle(_title(program, flight, what))
    fig.tight_layout()
    return _save(fig, out_dir / "ascent.png", plt)


def _ground_track_figure(out_dir, program, flight, plt):
    fig, ax = plt.subplots(figsize=(10, 5))
    where = ("latitude", "longitude")
    track = flight.series(where)
    if track is None:
        _note(ax, flight.why(where))
    else:
        _, (lat, lon), on_grid = track
        lat, lon = np.rad2deg(lat), np.rad2deg(lon)
        if on_grid:
            breaks = np.where(np.abs(np.diff(lon)) > 180)[0] + 1  # split at the date line
            for seg_lon, seg_lat in zip(np.split(lon, breaks), np.split(lat, breaks)):
                ax.plot(seg_lon, seg_lat, "b-", lw=1)
        else:
            ax.plot(lon, lat, "b.", ms=4, label="at the events only")
        ax.plot(lon[:1], lat[:1], "g^", label="launch")
        ax.plot(lon[-1:], lat[-1:], "rs", ms=4, label="end of flight")
        ax.legend(fontsize=8)
    ax.set_xlim(-180, 180)
    ax.set_ylim(-90, 90)
    ax.set_xlabel("longitude [deg]")
    ax.set_ylabel("geodetic latitude [deg]")
    ax.set_title(_title(program, flight, "ground track"))
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return _save(fig, out_dir / "ground_track.png", plt)


GNC_QUANTITIES = ("q_eci_body", "guidance.q_eci_body", "control.gimbal", "air.alpha", "air.beta", "air.v_air_body",
                  "navigation_error.position_norm", "navigation_error.velocity_norm", "navigation_error.attitude_angle")
"""Output quantities of a 6DOF flight with an autopilot and navigation; a deck that logs them all gets the flight
control figure (``gnc.png``) beside the time histories."""


def attitude_error_angle(q_eci_body, q_eci_cmd):
    """Angle [rad] of the rotation from the acting attitude to the commanded one, (n,) from (n, 4) scalar-first unit
    quaternions (:func:`~flightsim_jax._math.quaternion.rotation_angle`, the shorter way round)."""
    return np.asarray(rotation_angle(np.asarray(q_eci_body), np.asarray(q_eci_cmd)))


def _gnc_figure(out_dir, program, res, rows, keep, plt):
    """Attitude error (true attitude against guidance's command, and the navigated against the true), gimbal angles
    (with the actuators' position limits), angle of attack and sideslip (and the total angle of attack of the
    air-relative velocity), navigation position and velocity errors, against time; events as named grey lines
    (``rows``: :func:`event_rows`)."""
    t = np.asarray(res.grid)[keep]
    h = {k: np.asarray(res.history[k])[keep] for k in GNC_QUANTITIES}
    v = h["air.v_air_body"]
    speed = np.linalg.norm(v, axis=1)
    alpha_total = np.arccos(np.clip(v[:, 0] / np.where(speed > 0, speed, 1.0), -1.0, 1.0))
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    ax = axes[0, 0]
    ax.plot(t, np.rad2deg(attitude_error_angle(h["q_eci_body"], h["guidance.q_eci_body"])), label="true vs command")
    ax.plot(t, np.rad2deg(h["navigation_error.attitude_angle"]), label="navigated vs true")
    ax.set_ylabel("attitude error [deg]")
    ax = axes[0, 1]
    ax.plot(t, np.rad2deg(h["control.gimbal"][:, 0]), label="pitch")
    ax.plot(t, np.rad2deg(h["control.gimbal"][:, 1]), label="yaw")
    limits = getattr(program.models.control, "position_limits", None)
    if limits is not None:
        for lim in np.rad2deg(np.asarray(limits)):
            ax.axhline(lim, color="r", ls="--", lw=0.8)
    ax.set_ylabel("gimbal angle [deg]")
    ax = axes[1, 0]
    flying = np.where(speed > 50.0, 1.0, np.nan)  # on the pad the wind alone sets the angles (up to 90 deg)
    ax.plot(t, np.rad2deg(h["air.alpha"]) * flying, label="alpha")
    ax.plot(t, np.rad2deg(h["air.beta"]) * flying, label="beta")
    ax.plot(t, np.rad2deg(alpha_total) * flying, label="total")
    ax.set_ylabel("angle of attack [deg] (airspeed > 50 m/s)")
    ax = axes[1, 1]
    ax.plot(t, h["navigation_error.position_norm"], label="position [m]")
    ax.set_ylabel("navigation position error [m]")
    twin = ax.twinx()
    twin.plot(t, h["navigation_error.velocity_norm"], color="C1", label="velocity [m/s]")
    twin.set_ylabel("navigation velocity error [m/s]")
    for k, ax in enumerate(axes.flat):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        _event_lines(ax, rows, t[0], float(res.t_final), label=k < 2)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    fig.suptitle("flight control and navigation")
    fig.tight_layout()
    p = out_dir / "gnc.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


_TRACKING_UNITS = {"time": ("time_s", 1.0), "visible": ("visible", 1.0), "range": ("range_m", 1.0),
                   "azimuth": ("azimuth_deg", None), "elevation": ("elevation_deg", None),
                   "range_rate": ("range_rate_m_s", 1.0)}


def write_tracking_tables(out_dir, program, result) -> list[Path]:
    """CSV per ground station (``tracking_<NAME>.csv``): time, visible, range, azimuth, elevation, range rate,
    true and measured (angles in degrees; measured values ``nan`` where the station has no track), on
    the output grid up to the end of flight. None without stations (:mod:`flightsim_jax.tracking`)."""
    from ..tracking.table import tracking_table_numpy

    files = []
    for name, cols in tracking_table_numpy(program, result).items():
        header, data = [], []
        for col, values in cols.items():
            base = col.removeprefix("measured_")
            label, scale = _TRACKING_UNITS[base]
            header.append(("measured_" if col != base else "") + label)
            data.append(np.rad2deg(values) if scale is None else values * scale)
        p = Path(out_dir) / f"tracking_{name}.csv"
        with open(p, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            for row in np.stack(data, axis=1):
                w.writerow([repr(float(x)) for x in row])
        files.append(p)
    return files


def write_all(out_dir, program, result, figures=True) -> list[Path]:
    """Write the event log, history, summary, the tracking tables (a deck with ground stations) and (optionally)
    figures into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "events.csv", out / "history.csv", out / "summary.json"]
    write_event_log(files[0], program, result)
    write_history(files[1], program, result)
    files[2].write_text(json.dumps(summary(program, result), indent=2))
    files += write_tracking_tables(out, program, result)
    if figures:
        files += write_figures(out, program, result)
    return files
