"""Output processing: the event table, CSV logs, JSON summary and figures of a mission run.

Everything here works on NumPy copies of a :class:`MissionResult` (one trajectory, not a batch).
Units in files: SI, angles in degrees, altitudes in km where the column name says so. Apsis altitudes
(``apoapsis_altitude``, ``periapsis_altitude``, ``h_a``/``h_p``) are apsis radii less the Earth model's
``reference_radius()`` (the WGS-84 equatorial radius), not geodetic heights.
"""

import csv
import json
from pathlib import Path

import jax
import numpy as np

from .._math.quaternion import rotation_angle
from ..executive.trajectory import STATUS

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


def write_figures(out_dir, program, result) -> list[Path]:
    """PNG figures: altitude, speed, mass and dynamic pressure against time; ground track; with the
    :data:`GNC_QUANTITIES` logged (a 6DOF flight with autopilot and navigation), attitude error, gimbal angles, angle of
    attack and navigation error (``gnc.png``). Needs the ``plot`` extra (matplotlib); returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = jax.device_get(result)
    grid = np.asarray(res.grid)
    keep = grid <= float(res.t_final)
    t = grid[keep]
    h = res.history
    need = {"altitude", "inertial_speed", "mass", "dynamic_pressure", "latitude", "longitude"}
    missing = need - set(h)
    if missing:
        raise ValueError(f"figures need output quantities {sorted(missing)}")
    files = []
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for ax, (key, label, scale) in zip(axes.flat, [("altitude", "altitude [km]", 1e-3),
                                                   ("inertial_speed", "inertial speed [m/s]", 1.0),
                                                   ("mass", "mass [t]", 1e-3),
                                                   ("dynamic_pressure", "dynamic pressure [kPa]", 1e-3)]):
        ax.plot(t, np.asarray(h[key])[keep] * scale)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        for r in event_rows(program, res):
            ax.axvline(r["time"], color="0.7", lw=0.6)
    for ax in axes[1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"{program.layout.event_names[0]} … {program.layout.event_names[-1]}: time histories")
    fig.tight_layout()
    p = Path(out_dir) / "time_history.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    files.append(p)

    fig, ax = plt.subplots(figsize=(10, 5))
    lon = np.rad2deg(np.asarray(h["longitude"])[keep])
    lat = np.rad2deg(np.asarray(h["latitude"])[keep])
    breaks = np.where(np.abs(np.diff(lon)) > 180)[0] + 1  # split at the date line
    for seg_lon, seg_lat in zip(np.split(lon, breaks), np.split(lat, breaks)):
        ax.plot(seg_lon, seg_lat, "b-", lw=1)
    ax.plot(lon[:1], lat[:1], "g^", label="launch")
    ax.set_xlim(-180, 180)
    ax.set_ylim(-90, 90)
    ax.set_xlabel("longitude [deg]")
    ax.set_ylabel("geodetic latitude [deg]")
    ax.set_title("ground track")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    p = Path(out_dir) / "ground_track.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    files.append(p)
    if all(k in h for k in GNC_QUANTITIES):
        files.append(_gnc_figure(Path(out_dir), program, res, keep, plt))
    return files


GNC_QUANTITIES = ("q_eci_body", "guidance.q_eci_body", "control.gimbal", "air.alpha", "air.beta", "air.v_air_body",
                  "navigation_error.position_norm", "navigation_error.velocity_norm", "navigation_error.attitude_angle")
"""Output quantities of a 6DOF flight with an autopilot and navigation; a deck that logs them all gets the flight
control figure (``gnc.png``) beside the time histories."""


def attitude_error_angle(q_eci_body, q_eci_cmd):
    """Angle [rad] of the rotation from the acting attitude to the commanded one, (n,) from (n, 4) scalar-first unit
    quaternions (:func:`~flightsim_jax._math.quaternion.rotation_angle`, the shorter way round)."""
    return np.asarray(rotation_angle(np.asarray(q_eci_body), np.asarray(q_eci_cmd)))


def _gnc_figure(out_dir, program, res, keep, plt):
    """Attitude error (true attitude against guidance's command, and the navigated against the true), gimbal angles
    (with the actuators' position limits), angle of attack and sideslip (and the total angle of attack of the
    air-relative velocity), navigation position and velocity errors, against time; events as grey lines."""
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
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        for r in event_rows(program, res):
            ax.axvline(r["time"], color="0.7", lw=0.6)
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
