"""Figures of a Monte Carlo study, read from its dataset (a study directory or a DataFrame, as
:mod:`flightsim_jax.studies.statistics`), with units on every axis (:func:`unit`). Needs the ``plot`` extra
(matplotlib); PNG files.

What a dispersion analyst looks at first:

* ``targets.png``: the insertion quantities (:func:`targets`: the deck's ``[targeting]`` achieves where it has them,
  else the apsis altitudes at the insertion event) against their targets, the failed samples marked;
* ``insertion.png``: apoapsis against periapsis altitude at each insertion event, failed samples marked, the
  targets where the achieves name the apsides;
* ``correlations.png``: the dispersed inputs most correlated with each insertion quantity (Spearman's rank
  correlation: monotonic, not only linear, dependence; the same for the miss as for the value);
* ``impacts.png``: where the samples whose flight ended on the ground came down (:data:`GROUND_ALTITUDE`), if any.

And the statistics' pictures, from the successful samples only (as the statistics): ``histograms.png`` and
``scatter_matrix.png`` of the report's columns that vary (:func:`~flightsim_jax.studies.statistics.is_constant`:
a column an event criterion fixes is a number, kept in the report's table, not a histogram), and the dispersion
ellipses of the apsides and of the point over the ground at the ellipse event (``apsides_ellipse.png``,
``ground_ellipse.png``), each only where its covariance is not degenerate: the apsides after an event that fires on
the semi-major axis lie on a line (:class:`~flightsim_jax.studies.statistics.DegenerateCovariance`, which the report
states), a cut-off's apoapsis is its target to rounding, and a Gaussian ellipse drawn over such a cloud would show
a spread that is not there. Ellipses are drawn at k = 3 ("3σ", holding 98.89 % of a 2-D Gaussian) and at the 99.73 %
probability (k = 3.44), from :func:`~flightsim_jax.studies.statistics.ellipse`; the legend gives the fraction of
samples inside each. The study's statistics table itself, every column, is ``figures/statistics.csv`` of
``flightsim montecarlo report DIR --figures``.
"""

import dataclasses
import math
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..executive.trajectory import SUMMARY
from .statistics import DegenerateCovariance, as_frame, default_columns, ellipse, is_constant

ELLIPSES = (("3-sigma (98.89 %)", dict(sigma=3.0)), ("99.73 %", dict(probability=0.9973)))
GROUND_ALTITUDE = 1.0
"""[m] A sample whose end of flight (``final.altitude``) is at most this high ended on the ground: a deck's ground
event (the altitude falling through 0, found to within the executive's ``EVENT_TOLERANCE`` times the criterion's
scale: 1e-5 m at a scale of 1 km). A sample stopped by ``solver.min_altitude`` (status impact) is not one: the
dataset keeps its last event, not where it came down (``montecarlo rerun`` flies it again)."""
TOP_INPUTS = 8
"""Bars per panel of ``correlations.png``."""

_DEG = 180.0 / math.pi
UNITS = {
    "time": (1.0, "s"), "t_final": (1.0, "s"), "steps": (1.0, "steps"),
    "altitude": (1e-3, "km"), "apoapsis_altitude": (1e-3, "km"), "periapsis_altitude": (1e-3, "km"),
    "apoapsis_radius": (1e-3, "km"), "periapsis_radius": (1e-3, "km"), "semi_major_axis": (1e-3, "km"),
    "radius": (1e-3, "km"),
    "inertial_speed": (1.0, "m/s"), "earth_relative_speed": (1.0, "m/s"), "radial_velocity": (1.0, "m/s"),
    "horizontal_velocity": (1.0, "m/s"), "delta_v": (1.0, "m/s"),
    "mass": (1.0, "kg"), "mass_drop": (1.0, "kg"),
    "flight_path_angle": (_DEG, "deg"), "inertial_flight_path_angle": (_DEG, "deg"), "latitude": (_DEG, "deg"),
    "longitude": (_DEG, "deg"), "inclination": (_DEG, "deg"), "argument_of_latitude": (_DEG, "deg"),
    "raan": (_DEG, "deg"),
    "dynamic_pressure": (1e-3, "kPa"), "air.mach": (1.0, "-"), "eccentricity": (1.0, "-"),
    "energy": (1e-6, "MJ/kg"), "angular_momentum": (1e-6, "km^2/s"),
}
"""Plotted unit of each quantity of the dataset (:data:`~flightsim_jax.executive.trajectory.SUMMARY`, the final
elements, targeting's achieve quantities): ``(factor from the SI value, unit)``; lengths in km, angles in degrees."""


def quantity(column: str) -> str:
    """The quantity a dataset column holds: ``E5.plus.apoapsis_altitude`` -> ``apoapsis_altitude``,
    ``final.air.mach`` -> ``air.mach``, ``E5.time`` -> ``time``; a dispersed input's path as it is."""
    for q in UNITS:
        if column == q or column.endswith(f".{q}"):
            return q
    return column


def unit(column: str) -> tuple:
    """``(factor, unit)`` of a dataset column (:data:`UNITS`); a dispersed input in its deck units."""
    return UNITS.get(quantity(column), (1.0, "deck units"))


def label(column: str) -> str:
    """``column [unit]``."""
    return f"{column} [{unit(column)[1]}]"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _last_event_with(df, suffix):
    """The last event whose ``<event>.plus.<suffix>`` column has values (input order = column order)."""
    cols = [c for c in df.columns if c.endswith(f".plus.{suffix}") and df[c].notna().sum() >= 3]
    return cols[-1].split(".")[0] if cols else None


def input_columns(columns: Sequence[str]) -> list:
    """The dispersed inputs among a dataset's columns (:mod:`~flightsim_jax.studies.montecarlo`'s layout): every
    column but ``sample``, ``chunk``, ``status``, ``t_final``, ``final.*`` and the columns of the events (``E.*`` for
    each ``E`` with both ``E.time`` and ``E.steps``); deck paths start with their section (``events.``,
    ``tables.``, ``initial.`` ...), never with an event's name and a dot."""
    events = {c[: -len(".time")] for c in columns if c.endswith(".time")} & {
        c[: -len(".steps")] for c in columns if c.endswith(".steps")}
    return [c for c in columns if c not in ("sample", "chunk", "status", "t_final") and not c.startswith("final.")
            and c.split(".")[0] not in events]


@dataclasses.dataclass(frozen=True)
class Target:
    """An insertion quantity of a study: ``label`` (``radius@E5+``), ``quantity``, the dataset columns it is read
    from (``prefix``: ``E5.plus.``, ``E5.minus.`` or ``final.`` for the end of flight), every sample's ``values``
    [SI] (NaN where the sample did not reach it), and the ``desired`` value and ``tolerance`` [SI] (None without a
    ``[targeting]`` section)."""

    label: str
    quantity: str
    prefix: str
    values: np.ndarray
    desired: float | None = None
    tolerance: float | None = None


def _where(prefix):
    """``E5 t+``, ``E5 t-``, ``end of flight``: the instant of a column prefix."""
    if prefix == "final.":
        return "end of flight"
    event, side = prefix.split(".")[:2]
    return f"{event} t{'+' if side == 'plus' else '-'}"


def _achieved(df, quantity_name, prefix):
    """Every sample's value of an achieve quantity from the dataset columns at ``prefix`` (``E5.plus.``,
    ``final.``), or a string saying why the dataset does not give it. The state quantities of targeting
    (:data:`~flightsim_jax.executive.quantities.STATE_QUANTITIES`) follow exactly from the logged summary: with
    ``v`` the inertial speed and ``gamma`` the inertial flight-path angle (``asin(r.v / (|r||v|))``), the radial
    velocity is ``v sin(gamma)``, the horizontal ``v cos(gamma)``, and the radius is ``mu / (v^2/2 + mu/(2a))``
    (vis-viva) with each sample's ``mu = -2 a E`` of its final semi-major axis and energy (the gravity model's, as
    the elements were computed with it)."""
    event = prefix.split(".")[0]
    needs = {"radial_velocity": ("inertial_speed", "inertial_flight_path_angle"),
             "horizontal_velocity": ("inertial_speed", "inertial_flight_path_angle"),
             "radius": ("inertial_speed", "semi_major_axis")}.get(quantity_name, (quantity_name,))
    columns = [f"{prefix}{q}" for q in needs] + (["final.semi_major_axis", "final.energy"]
                                                 if quantity_name == "radius" else [])
    if quantity_name == "mass_drop" and prefix != "final.":
        columns = [f"{event}.minus.mass", f"{event}.plus.mass"]
    elif quantity_name not in SUMMARY and quantity_name not in ("radial_velocity", "horizontal_velocity", "radius"):
        return f"{quantity_name}: not in the dataset (it logs the t-/t+ summary quantities, not the state vectors)"
    if any(c not in df.columns for c in columns):
        return f"{quantity_name}: needs the dataset columns {columns}"
    v = {c: df[c].to_numpy(float) for c in columns}
    if quantity_name == "mass_drop":
        return v[columns[0]] - v[columns[1]]
    if quantity_name in ("radial_velocity", "horizontal_velocity"):
        trig = np.sin if quantity_name == "radial_velocity" else np.cos
        return v[columns[0]] * trig(v[columns[1]])
    if quantity_name == "radius":
        mu = -2.0 * v["final.semi_major_axis"] * v["final.energy"]
        return mu / (0.5 * v[columns[0]] ** 2 + mu / (2.0 * v[columns[1]]))
    return v[columns[0]]


def targets(df, spec=None, event: str | None = None) -> tuple:
    """``(targets, notes)``: the study's insertion quantities (:class:`Target`) and a line for each achieve the
    dataset cannot give. With a ``[targeting]`` section in ``spec`` (the study's deck), its achieves, each against
    its desired value and tolerance (the study flies the deck's values, not the targeted ones: the miss is the
    dispersed flight's); otherwise the t⁺ apoapsis and periapsis altitude at ``event`` (default: the last event
    with both apsides logged, e.g. an orbit insertion), without a target (none without such an event)."""
    if spec is not None and spec.targeting is not None:
        from .targeting import problem_from_deck
        from .vary_achieve import END

        names = {e.name for e in spec.events}
        found, notes = [], []
        for a in problem_from_deck(spec.targeting).achieve:
            prefix = "final." if a.event == END and a.event not in names else f"{a.event}.{a.side}."
            values = _achieved(df, a.quantity, prefix)
            if isinstance(values, str):
                notes.append(f"{a.label}: {values}")
            else:
                found.append(Target(a.label, a.quantity, prefix, values, a.desired, a.tolerance))
        return found, notes
    event = event or _last_event_with(df, "apoapsis_altitude")
    if event is None or f"{event}.plus.periapsis_altitude" not in df.columns:
        return [], []
    return [Target(f"{q}@{event}+", q, f"{event}.plus.", df[f"{event}.plus.{q}"].to_numpy(float))
            for q in ("apoapsis_altitude", "periapsis_altitude")], []


def write_figures(data, out, columns: Sequence[str] | None = None, *, event: str | None = None,
                  scatter: int = 5, spec=None) -> list:
    """Write the study's figures (module docstring) into ``out``; returns the paths written. ``columns``: what the
    histograms show (default: the report's, :func:`~flightsim_jax.studies.statistics.default_columns`, those that
    vary); the scatter matrix takes the first ``scatter`` of them. ``event``: the insertion event without a
    ``[targeting]`` section, and the ellipses' (default: the last event with both apsides logged). ``spec``: the
    study's deck, for its ``[targeting]`` achieves (default: the study directory's, :func:`~flightsim_jax.studies.
    montecarlo.load_spec`; none for a DataFrame)."""
    import pandas as pd

    plt = _pyplot()
    df = as_frame(data)
    if spec is None and not isinstance(data, pd.DataFrame):
        from .montecarlo import load_spec

        spec = load_spec(data)
    ok = df[df["status"] == 0]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cols = [c for c in (columns or default_columns(df.columns)) if c in df.columns and ok[c].notna().sum() >= 2
            and not is_constant(ok[c].to_numpy(float))]
    written = [p for p in (_histograms(ok, cols, out, plt), _scatter_matrix(ok, cols[:scatter], out, plt)) if p]
    found, notes = targets(df, spec, event)
    if found or notes:
        written.append(_targets_figure(df, found, notes, out, plt))
    if any(f"{t.prefix}periapsis_altitude" in df.columns for t in found):
        written.append(_insertion_figure(df, found, out, plt))
    inputs = [c for c in input_columns(df.columns) if not is_constant(ok[c].to_numpy(float))]
    if found and inputs:
        written.append(_correlations_figure(df, found, inputs, out, plt))
    if "final.altitude" in df.columns and np.any(df["final.altitude"].to_numpy(float) <= GROUND_ALTITUDE):
        written.append(_impacts_figure(df, out, plt))
    event = event or _last_event_with(ok, "apoapsis_altitude")
    if event is not None and f"{event}.plus.periapsis_altitude" in ok.columns:
        written.append(_ellipse_figure(ok[f"{event}.plus.apoapsis_altitude"], ok[f"{event}.plus.periapsis_altitude"],
                                       1e-3, f"{event} t+ apoapsis altitude [km]",
                                       f"{event} t+ periapsis altitude [km]", f"{event} apsides",
                                       out / "apsides_ellipse.png", plt))
    if event is not None and f"{event}.plus.latitude" in ok.columns:
        written.append(_ellipse_figure(ok[f"{event}.plus.longitude"], ok[f"{event}.plus.latitude"], _DEG,
                                       f"{event} t+ longitude [deg]", f"{event} t+ geodetic latitude [deg]",
                                       f"{event} point over the ground", out / "ground_ellipse.png", plt, math.pi))
    return [p for p in written if p is not None]


def _save(fig, path, plt):
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _bins(n):
    return min(50, max(10, n // 20))


def _histograms(ok, cols, out, plt):
    if not cols:
        return None
    n = len(cols)
    ncol = min(4, n)
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.5 * nrow), squeeze=False, layout="constrained")
    for ax, c in zip(axes.flat, cols):
        factor, u = unit(c)
        ax.hist(ok[c].dropna().to_numpy(float) * factor, bins=_bins(len(ok)))
        ax.set_title(c, fontsize=7)
        ax.set_xlabel(f"[{u}]", fontsize=6)  # with matplotlib's offset (+x at the axis end) where the spread is small
        ax.set_ylabel("samples", fontsize=6)
        ax.xaxis.set_major_locator(plt.MaxNLocator(4))
        ax.tick_params(labelsize=6)
        ax.xaxis.get_offset_text().set_fontsize(6)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(f"{len(ok)} successful samples: the report's columns that vary", fontsize=9)
    return _save(fig, out / "histograms.png", plt)


def _scatter_matrix(ok, picked, out, plt):
    if len(picked) < 2:
        return None
    k = len(picked)
    fig, axes = plt.subplots(k, k, figsize=(2.0 * k, 2.0 * k), squeeze=False, layout="constrained")
    for i, ci in enumerate(picked):
        for j, cj in enumerate(picked):
            ax = axes[i, j]
            if i == j:
                ax.hist(ok[ci].dropna().to_numpy(float) * unit(ci)[0], bins=30)
            else:
                ax.plot(ok[cj].to_numpy(float) * unit(cj)[0], ok[ci].to_numpy(float) * unit(ci)[0], ".", ms=1.5,
                        alpha=0.5)
            for axis, ticks in ((ax.xaxis, 3), (ax.yaxis, 4)):
                axis.set_major_locator(plt.MaxNLocator(ticks))
                axis.get_offset_text().set_fontsize(5)
            ax.tick_params(labelsize=5)
            if i == k - 1:
                ax.set_xlabel(label(cj), fontsize=5)
            if j == 0:
                ax.set_ylabel(label(ci) if i else f"{label(ci)}\n(diagonal: samples)", fontsize=5)
    return _save(fig, out / "scatter_matrix.png", plt)


def _note(ax, text, y=0.5, size=7):
    ax.text(0.5, y, textwrap.fill(text, 60), transform=ax.transAxes, ha="center", va="center", fontsize=size,
            color="0.3")


def _failed_label(failed, reached, outside):
    text = f"{failed} failed, {reached} of them reached it"
    return text + (f" ({outside} off the axes: drawn at the edge)" if outside else "")


SI = {"km": "m", "kPa": "Pa", "MJ/kg": "J/kg", "km^2/s": "m^2/s"}
"""The SI unit of each plotted unit of :data:`UNITS` that is not one: misses are drawn in the units of the deck's
tolerances (angles in degrees)."""


def _targets_figure(df, found, notes, out, plt):
    """One panel per target: the histogram of the successful samples' miss (achieved - desired, in the units of the
    tolerance; the value where there is no target) with the desired value and the tolerance band where they fall
    on the axes (the axes span the samples: a miss much larger than the tolerance reads off the axis), the failed
    samples that reached the event as red ticks (clipped to the axes); a constant value (an event criterion's
    target) as a note."""
    ok = (df["status"] == 0).to_numpy()
    failed = int((~ok).sum())
    n = max(len(found), 1)
    ncol = min(3, n)
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.0 * ncol, 3.0 * nrow), squeeze=False, layout="constrained")
    for ax, t in zip(axes.flat, found):
        shown, u = UNITS[t.quantity]
        if t.desired is not None:
            factor, u_miss = (shown, u) if u == "deg" else (1.0, SI.get(u, u))
            x = (t.values - t.desired) * factor
            ax.set_xlabel(f"achieved - desired [{u_miss}]", fontsize=7)
            ax.set_title(textwrap.fill(f"{t.label}: desired {t.desired * shown:.10g} {u}, tolerance "
                                       f"{t.tolerance * factor:.3g} {u_miss}", 60), fontsize=7)
        else:
            x, u_miss = t.values * shown, u
            ax.set_xlabel(f"[{u}]", fontsize=7)
            ax.set_title(t.label, fontsize=7)
        ax.set_ylabel("samples", fontsize=7)
        good, bad = x[ok & np.isfinite(x)], x[~ok & np.isfinite(x)]
        if good.size and is_constant(t.values[ok & np.isfinite(x)]):
            _note(ax, f"constant over the {good.size} successful samples: {good[0]:.9g} {u_miss} (an event "
                      "criterion's target)")
            ax.set_yticks([])
        elif good.size:
            ax.hist(good, bins=_bins(good.size), color="C0", label=f"{good.size} successful")
            x0, x1 = good.min(), good.max()
            lo, hi = _margin(x0, x1)
            if failed:
                ax.plot(np.clip(bad, x0, x1), np.zeros(bad.size), "r|", ms=12,
                        label=_failed_label(failed, bad.size, int(np.sum((bad < x0) | (bad > x1)))))
            if t.desired is not None:
                tol = t.tolerance * factor
                if lo <= 0.0 <= hi:
                    ax.axvline(0.0, color="k", lw=0.8, label="desired")
                else:
                    ax.set_xlabel(f"{ax.get_xlabel()}: 0 lies {'right' if hi < 0 else 'left'} of the axes",
                                  fontsize=7)
                if -tol < hi and tol > lo:
                    ax.axvspan(-tol, tol, color="g", alpha=0.2, label="tolerance")
            ax.set_xlim(lo, hi)
            ax.legend(fontsize=6)
        else:
            _note(ax, "no successful sample reached it")
        ax.xaxis.set_major_locator(plt.MaxNLocator(5))
        ax.tick_params(labelsize=6)
    for ax in list(axes.flat)[len(found):]:
        ax.set_visible(False)
    if not found:
        axes[0, 0].set_visible(True)
        axes[0, 0].set_axis_off()
    heading = "the deck's [targeting] achieves" if found and found[0].desired is not None else "insertion apsides"
    title = f"{heading} over {len(df)} samples ({int(ok.sum())} successful)"
    fig.suptitle("\n".join([title, *(textwrap.fill(s, 150) for s in notes)]), fontsize=8)
    return _save(fig, out / "targets.png", plt)


def _insertion_figure(df, found, out, plt):
    """Apoapsis against periapsis altitude [km] at each instant the targets are read at, the successful samples as
    dots and the failed ones that reached it as red crosses (clipped to the successful samples' range), the circular
    orbits' diagonal, and the achieves' apsis targets where the deck names them."""
    ok = (df["status"] == 0).to_numpy()
    where = [p for p in dict.fromkeys(t.prefix for t in found) if f"{p}periapsis_altitude" in df.columns]
    fig, axes = plt.subplots(1, len(where), figsize=(5.0 * len(where), 4.5), squeeze=False, layout="constrained")
    for ax, prefix in zip(axes.flat, where):
        apo = df[f"{prefix}apoapsis_altitude"].to_numpy(float) * 1e-3
        peri = df[f"{prefix}periapsis_altitude"].to_numpy(float) * 1e-3
        finite = np.isfinite(apo) & np.isfinite(peri)
        good, bad = ok & finite, ~ok & finite
        ax.plot(apo[good], peri[good], ".", ms=3, alpha=0.6, label=f"{int(good.sum())} successful")
        if good.any():
            (x0, x1), (y0, y1) = (apo[good].min(), apo[good].max()), (peri[good].min(), peri[good].max())
            outside = int(np.sum(bad & ((apo < x0) | (apo > x1) | (peri < y0) | (peri > y1))))
            if not ok.all():
                ax.plot(np.clip(apo[bad], x0, x1), np.clip(peri[bad], y0, y1), "rx", ms=5,
                        label=_failed_label(int((~ok).sum()), int(bad.sum()), outside))
            lo, hi = min(x0, y0), max(x1, y1)
            ax.plot([lo, hi], [lo, hi], ":", color="0.5", lw=0.8, label="circular (apoapsis = periapsis)")
            # a coordinate constant to rounding (a cut-off's target apoapsis) spans the other's range, not its noise
            flat = is_constant(apo[good]), is_constant(peri[good])
            span = max(0.0 if flat[0] else x1 - x0, 0.0 if flat[1] else y1 - y0)
            ax.set_xlim(*(_around(x0, span) if flat[0] else _margin(x0, x1)))
            ax.set_ylim(*(_around(y0, span) if flat[1] else _margin(y0, y1)))
        for t in found:
            if t.prefix == prefix and t.desired is not None and t.quantity in ("apoapsis_altitude",
                                                                               "periapsis_altitude"):
                line = ax.axvline if t.quantity == "apoapsis_altitude" else ax.axhline
                line(t.desired * 1e-3, color="k", lw=0.8, label=f"target {t.label}")
        ax.ticklabel_format(useOffset=False)
        ax.xaxis.set_major_locator(plt.MaxNLocator(5))
        ax.set_xlabel(f"{_where(prefix)} apoapsis altitude [km]")
        ax.set_ylabel(f"{_where(prefix)} periapsis altitude [km]")
        ax.set_title(f"apsides at {_where(prefix)}", fontsize=8)
        ax.legend(fontsize=6)
        ax.grid(True, alpha=0.3)
    return _save(fig, out / "insertion.png", plt)


def _margin(lo, hi):
    pad = 0.05 * (hi - lo) if hi > lo else max(abs(lo) * 1e-9, 1e-12)
    return lo - pad, hi + pad


def _around(value, span):
    """Axis limits centred on ``value`` spanning ``span`` (1 where that is zero), with :func:`_margin`'s margin."""
    half = 0.55 * (span if span > 0 else 1.0)
    return value - half, value + half


def _ranks_correlation(x, y):
    from scipy.stats import rankdata

    return float(np.corrcoef(rankdata(x), rankdata(y))[0, 1])


def _correlations_figure(df, found, inputs, out, plt):
    """Per target, the :data:`TOP_INPUTS` dispersed inputs with the largest Spearman rank correlation (over the
    successful samples) with it, as bars; the band ``|rho| < 2 / sqrt(n - 1)`` is where a correlation cannot be told
    from none (twice the null's standard deviation). A target constant over the samples (an event criterion's
    target) has no correlation: a note."""
    ok = df[df["status"] == 0]
    n = max(len(found), 1)
    ncol = min(2, n)
    nrow = math.ceil(n / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(6.5 * ncol, (0.35 * TOP_INPUTS + 1.2) * nrow), squeeze=False,
                             layout="constrained")
    okmask = (df["status"] == 0).to_numpy()
    for ax, t in zip(axes.flat, found):
        y = t.values[okmask]
        finite = np.isfinite(y)
        ax.set_title(t.label, fontsize=8)
        ax.set_xlabel("Spearman rank correlation [-]", fontsize=7)
        if finite.sum() < 3 or is_constant(y[finite]):
            _note(ax, f"{t.label}: fewer than 3 successful samples reached it" if finite.sum() < 3 else
                  f"{t.label} is constant over the successful samples (an event criterion's target): no correlation")
            ax.set_yticks([])
            continue
        rho = {c: _ranks_correlation(ok[c].to_numpy(float)[finite], y[finite]) for c in inputs}
        top = sorted((c for c in rho if np.isfinite(rho[c])), key=lambda c: -abs(rho[c]))[:TOP_INPUTS][::-1]
        ax.barh(range(len(top)), [rho[c] for c in top], color=["C3" if rho[c] < 0 else "C0" for c in top])
        ax.set_yticks(range(len(top)), top, fontsize=6)
        noise = 2.0 / math.sqrt(finite.sum() - 1)
        ax.axvspan(-noise, noise, color="0.85", zorder=0, label=f"|rho| < 2/sqrt(n-1) = {noise:.2f}: noise")
        ax.set_xlim(-1, 1)
        ax.axvline(0.0, color="k", lw=0.6)
        ax.legend(fontsize=6, loc="lower right")
        ax.tick_params(axis="x", labelsize=6)
    for ax in list(axes.flat)[len(found):]:
        ax.set_visible(False)
    fig.suptitle(f"dispersed inputs most correlated with each target ({len(ok)} successful samples)", fontsize=9)
    return _save(fig, out / "correlations.png", plt)


def _impacts_figure(df, out, plt):
    """Longitude and geodetic latitude [deg] of the end of flight of the samples that ended on the ground
    (:data:`GROUND_ALTITUDE`), successful and failed marked apart; the samples stopped below ``solver.min_altitude``
    counted in a note (the dataset does not hold where they came down)."""
    down = df["final.altitude"].to_numpy(float) <= GROUND_ALTITUDE
    ok = (df["status"] == 0).to_numpy()
    lon, lat = (df[f"final.{q}"].to_numpy(float) * _DEG for q in ("longitude", "latitude"))
    fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
    ax.plot(lon[down & ok], lat[down & ok], ".", ms=4, label=f"{int((down & ok).sum())} successful")
    if (down & ~ok).any():
        ax.plot(lon[down & ~ok], lat[down & ~ok], "rx", ms=5, label=f"{int((down & ~ok).sum())} failed")
    stopped = int(np.sum(df["status"].to_numpy() == 4))  # executive.trajectory.STATUS[4]: impact
    if stopped:
        _note(ax, f"{stopped} samples stopped below solver.min_altitude (status impact): not drawn, the dataset "
                  "keeps their last event, not where they came down (flightsim montecarlo rerun DIR --sample I)",
              y=0.06, size=6)
    ax.ticklabel_format(useOffset=False)
    ax.set_xlabel("longitude [deg]")
    ax.set_ylabel("geodetic latitude [deg]")
    ax.set_title(f"ground impact points: {int(down.sum())} of {len(df)} samples ended on the ground", fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, out / "impacts.png", plt)


def _ellipse_figure(x, y, scale, xlabel, ylabel, title, path, plt, magnitude=0.0):
    """The samples and their two :data:`ELLIPSES`, or None (no figure) where their covariance is degenerate, or one
    coordinate is constant to rounding (:func:`~flightsim_jax.studies.statistics.is_constant` with ``magnitude``: the
    ellipse would be drawn over the root finder's or the rounding's noise, e.g. a cut-off's apoapsis, the latitude of
    an equatorial flight)."""
    from matplotlib.patches import Ellipse

    if is_constant(x, magnitude) or is_constant(y, magnitude):
        return None
    try:
        found = [(name, ellipse(x, y, names=(x.name or "x", y.name or "y"), **kw)) for name, kw in ELLIPSES]
    except DegenerateCovariance:
        return None
    fig, ax = plt.subplots(figsize=(5, 4.5), layout="constrained")
    ax.plot(np.asarray(x) * scale, np.asarray(y) * scale, ".", ms=2, alpha=0.5, label=f"{len(x)} samples")
    for (name, e), style in zip(found, ("-", "--")):
        ax.add_patch(Ellipse(e["center"] * scale, 2 * e["semi_axes"][0] * scale, 2 * e["semi_axes"][1] * scale,
                             angle=math.degrees(e["angle"]), fill=False, ls=style, lw=1.2,
                             label=f"{name}: holds {100 * e['inside']:.2f} %"))
    ax.ticklabel_format(useOffset=False)
    ax.legend(fontsize=7)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=8)
    return _save(fig, path, plt)
