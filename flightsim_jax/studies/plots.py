"""Figures of a Monte Carlo study, read from its dataset (a study directory or a DataFrame, as
:mod:`flightsim_jax.studies.statistics`): histograms, a scatter matrix, and dispersion ellipses of the insertion
apsides and of the point over the ground (latitude/longitude at an event's t⁺). Failed samples are left
out, as in the statistics. Needs the ``plot`` extra (matplotlib); PNG files.

Ellipses are drawn at k = 3 ("3σ", holding 98.89 % of a 2-D Gaussian) and at the 99.73 % probability (k = 3.44),
from :func:`flightsim_jax.studies.statistics.ellipse`; the legend gives the fraction of samples inside each.
"""

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .statistics import DegenerateCovariance, _frame, default_columns, ellipse

ELLIPSES = (("3-sigma (98.89 %)", dict(sigma=3.0)), ("99.73 %", dict(probability=0.9973)))


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _successful(data):
    df = _frame(data)
    return df[df["status"] == 0]


def _last_event_with(df, suffix):
    """The last event whose ``<event>.plus.<suffix>`` column has values (input order = column order)."""
    cols = [c for c in df.columns if c.endswith(f".plus.{suffix}") and df[c].notna().sum() >= 3]
    return cols[-1].split(".")[0] if cols else None


def _ellipse_axes(ax, x, y, scale=1.0):
    from matplotlib.patches import Ellipse

    ax.plot(np.asarray(x) * scale, np.asarray(y) * scale, ".", ms=2, alpha=0.5, label=f"{len(x)} samples")
    for (label, kw), style in zip(ELLIPSES, ("-", "--")):
        try:
            e = ellipse(x, y, names=(getattr(x, "name", None) or "x", getattr(y, "name", None) or "y"), **kw)
        except DegenerateCovariance as d:  # singular covariance (a constant or a fully correlated pair): no ellipse
            import textwrap

            ax.text(0.02, 0.98, textwrap.fill(str(d), 80), transform=ax.transAxes, va="top", fontsize=6)
            break
        ax.add_patch(Ellipse(e["center"] * scale, 2 * e["semi_axes"][0] * scale, 2 * e["semi_axes"][1] * scale,
                             angle=math.degrees(e["angle"]), fill=False, ls=style, lw=1.2,
                             label=f"{label}: holds {100 * e['inside']:.2f} %"))
    ax.legend(fontsize=7)


def write_figures(data, out, columns: Sequence[str] | None = None, *, event: str | None = None,
                  scatter: int = 5) -> list:
    """Write ``histograms.png``, ``scatter_matrix.png``, ``apsides_ellipse.png`` and ``ground_ellipse.png``
    (those the dataset has columns for) into ``out``; returns the paths written. ``columns``: what the histograms
    show (default: the report's, :func:`~flightsim_jax.studies.statistics.default_columns`); the scatter matrix
    takes the first ``scatter`` of them. The ellipses are at t⁺ of ``event`` (default: the last event with both
    apsides logged, e.g. an orbit insertion)."""
    plt = _pyplot()
    df = _successful(data)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cols = [c for c in (columns or default_columns(df.columns)) if c in df.columns and df[c].notna().sum() >= 2
            and np.nanstd(df[c].to_numpy(float)) > 0]
    written = []
    if cols:
        n = len(cols)
        ncol = min(4, n)
        nrow = math.ceil(n / ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.4 * nrow), squeeze=False)
        for ax, c in zip(axes.flat, cols):
            ax.hist(df[c].dropna().to_numpy(float), bins=min(50, max(10, len(df) // 20)))
            ax.set_title(c, fontsize=7)
            ax.tick_params(labelsize=6)
        for ax in list(axes.flat)[n:]:
            ax.set_visible(False)
        fig.suptitle(f"{len(df)} successful samples", fontsize=9)
        fig.tight_layout()
        written.append(out / "histograms.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    picked = cols[:scatter]
    if len(picked) >= 2:
        k = len(picked)
        fig, axes = plt.subplots(k, k, figsize=(2.0 * k, 2.0 * k), squeeze=False)
        for i, ci in enumerate(picked):
            for j, cj in enumerate(picked):
                ax = axes[i, j]
                if i == j:
                    ax.hist(df[ci].dropna().to_numpy(float), bins=30)
                else:
                    ax.plot(df[cj].to_numpy(float), df[ci].to_numpy(float), ".", ms=1.5, alpha=0.5)
                ax.tick_params(labelsize=5)
                if i == k - 1:
                    ax.set_xlabel(cj, fontsize=5)
                if j == 0:
                    ax.set_ylabel(ci, fontsize=5)
        fig.tight_layout()
        written.append(out / "scatter_matrix.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    event = event or _last_event_with(df, "apoapsis_altitude")
    if event is not None and f"{event}.plus.periapsis_altitude" in df.columns:
        fig, ax = plt.subplots(figsize=(5, 4.5))
        _ellipse_axes(ax, df[f"{event}.plus.apoapsis_altitude"], df[f"{event}.plus.periapsis_altitude"], 1e-3)
        ax.set_xlabel(f"{event} t+ apoapsis altitude [km]")
        ax.set_ylabel(f"{event} t+ periapsis altitude [km]")
        fig.tight_layout()
        written.append(out / "apsides_ellipse.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    if event is not None and f"{event}.plus.latitude" in df.columns:
        lat, lon = df[f"{event}.plus.latitude"], df[f"{event}.plus.longitude"]
        fig, ax = plt.subplots(figsize=(5, 4.5))
        _ellipse_axes(ax, lon, lat, 180.0 / math.pi)
        ax.set_xlabel(f"{event} t+ longitude [deg]")
        ax.set_ylabel(f"{event} t+ geodetic latitude [deg]")
        ax.set_title(f"{event} point over the ground", fontsize=8)
        fig.tight_layout()
        written.append(out / "ground_ellipse.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    return written
