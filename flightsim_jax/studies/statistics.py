"""Statistics of a Monte Carlo study, read from its Parquet dataset (never from an in-memory batch).

* :func:`describe`: per column (event times, t⁻/t⁺ summaries, final elements) the count, mean, standard deviation
  and the percentiles 0.135 / 2.5 / 50 / 97.5 / 99.865 % (the ±3σ and ±2σ-ish two-sided points of a normal), each
  with a bootstrap confidence interval (``scipy.stats.bootstrap``, percentile method); failed samples (status
  ≠ 0) are excluded and listed (:func:`status_table`).
* :func:`ellipse`: a 2-D dispersion ellipse at a stated probability. For a 2-D Gaussian the ellipse
  ``d^2 = k^2`` (Mahalanobis) holds ``P = 1 - exp(-k^2 / 2)`` (chi-square, 2 degrees of freedom): the "3σ"
  ellipse (k = 3) holds 98.89 %, not 99.73 %; the 99.73 % ellipse has k = 3.44.
* :func:`samples_for_reliability`: the number of samples, all successful (or with at most ``failures``), needed
  to show a success probability R at confidence C (binomial order statistics; zero failures: ``n = ln(1 - C) /
  ln R`` rounded up, 852 for R = 99.73 % at C = 90 %).
"""

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats

from ..executive.trajectory import STATUS

PERCENTILES = (0.135, 2.5, 50.0, 97.5, 99.865)
"""Percentiles [%] of :func:`describe`."""
THREE_SIGMA_2D = 1.0 - math.exp(-4.5)
"""Probability inside the "3σ" ellipse of a 2-D Gaussian: 0.98889."""


def as_frame(data, columns=None):
    """``data`` as a pandas DataFrame: a DataFrame as it is, else a study directory read by
    :func:`~.montecarlo.load_dataset` (only ``sample``, ``status`` and ``columns``, where given)."""
    import pandas as pd

    if isinstance(data, pd.DataFrame):
        return data
    from .montecarlo import load_dataset

    return load_dataset(data, columns=None if columns is None else ["sample", "status", *columns])


CONSTANT_RTOL = 1e-12
"""Relative spread below which a column is one value (:func:`is_constant`)."""


def is_constant(x, scale: float = 0.0) -> bool:
    """Whether the finite values of ``x`` are one value to rounding and root finding: their spread at most
    :data:`CONSTANT_RTOL` of their largest magnitude, or of ``scale`` where that is larger (no finite value: constant
    too). A quantity an event criterion fires on (the time since an event, a cut-off's apoapsis, a semi-major axis) is
    its target to the root finder's tolerance: on the bundled deck's study the spreads of E2.time, E7's apoapsis
    altitude and E9's semi-major axis are 7.5e-14, 4.1e-14 and 1.1e-13 of their values, while the smallest spread of a
    dispersed quantity is 6.7e-11 (the final semi-major axis, moved by J2 after E9). ``scale``: the magnitude the
    rounding is relative to where the values sit at zero, e.g. pi for an angle [rad] (the latitude of an equatorial
    flight: 6e-18 rad of rounding in tests/data/burn_to_apoapsis.toml). Such a column is a number, not a
    distribution: the report's table keeps it, the histograms leave it out."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return x.size == 0 or bool(np.ptp(x) <= CONSTANT_RTOL * max(np.max(np.abs(x)), scale))


def status_table(data) -> dict:
    """``{"counts": {status name: count}, "failed": [(sample, status name), ...]}`` of a dataset (directory or
    DataFrame)."""
    df = as_frame(data, [])
    counts = {STATUS.get(int(c), f"status {c}"): int(n) for c, n in df["status"].value_counts().sort_index().items()}
    bad = df[df["status"] != 0]
    return {"counts": counts, "failed": [(int(s), STATUS.get(int(c), str(c))) for s, c in zip(bad["sample"],
                                                                                             bad["status"])]}


def default_columns(columns: Sequence[str]) -> list:
    """The report's columns: each event's time, apsis altitudes and speed at t⁺, and the final elements."""
    keep = []
    for c in columns:
        if c.endswith(".time") or c.startswith("final.") or any(
                c.endswith(f".plus.{q}") for q in ("apoapsis_altitude", "periapsis_altitude", "inertial_speed",
                                                   "altitude")):
            keep.append(c)
    return keep


def describe(data, columns: Sequence[str] | None = None, *, confidence: float = 0.95, n_resamples: int = 999,
             seed: int = 0):
    """Statistics of ``columns`` (default :func:`default_columns`) over the successful samples (status 0) of a
    dataset (a study directory or its DataFrame). Returns a pandas DataFrame indexed by column: ``n``, ``mean``,
    ``std`` (ddof 1), ``p<q>`` for each of :data:`PERCENTILES`, and ``<stat>_lo``/``<stat>_hi``: the bootstrap
    ``confidence`` interval of each (``n_resamples`` resamples, generator ``seed``). Columns with NaN in successful
    samples (events that did not fire in all of them) use the samples where they are finite (``n`` says how many).
    """
    import pandas as pd

    df = as_frame(data, columns)
    ok = df[df["status"] == 0]
    if columns is None:
        columns = default_columns([c for c in df.columns if c not in ("sample", "chunk", "status")])
    rng = np.random.default_rng(seed)
    stat_names = ["mean", "std"] + [f"p{q:g}" for q in PERCENTILES]

    def statistic(x, axis=-1):
        return np.concatenate([np.mean(x, axis=axis)[None], np.std(x, axis=axis, ddof=1)[None],
                               np.percentile(x, PERCENTILES, axis=axis)])

    out = {}
    for c in columns:
        x = ok[c].to_numpy(dtype=float)
        x = x[np.isfinite(x)]
        row = {"n": x.size}
        if x.size >= 2:
            point = statistic(x)
            if np.ptp(x) > 0:
                boot = stats.bootstrap((x,), statistic, confidence_level=confidence, n_resamples=n_resamples,
                                       method="percentile", vectorized=True, rng=rng)
                lo, hi = boot.confidence_interval
            else:
                lo = hi = point
            for name, p, a, b in zip(stat_names, point, lo, hi):
                row[name], row[f"{name}_lo"], row[f"{name}_hi"] = float(p), float(a), float(b)
        out[c] = row
    return pd.DataFrame.from_dict(out, orient="index")


class DegenerateCovariance(ValueError):
    """The samples of :func:`ellipse` span fewer than two dimensions, so no 2-D ellipse exists.

    ``kind``: ``"few"`` (fewer than 3 finite samples), ``"point"`` (both coordinates constant), ``"constant"``
    (one coordinate constant: ``constant`` names it, 0 for x, 1 for y) or ``"line"`` (the two fully correlated:
    the samples lie on ``y = center[1] + slope (x - center[0])`` to rounding). ``center`` (2,) and ``std`` (2,)
    (ddof 1) are the samples' mean and standard deviations, ``rho`` their correlation (NaN unless ``"line"``),
    ``tolerance`` the bound on ``1 - |rho|`` below which they count as fully correlated (:func:`rank_tolerance`),
    ``slope_tolerance`` the rounding bound on ``slope`` (``tolerance`` plus ``2 eps (max|x| / std_x + max|y| /
    std_y)``: the samples' own rounding, relative ``eps`` of each value, moves the slope in first order), ``n``
    the number of finite samples."""

    def __init__(self, message, *, kind, n, center, std, rho=math.nan, slope=math.nan, constant=None,
                 tolerance=math.nan, slope_tolerance=math.nan):
        super().__init__(message)
        self.kind, self.n, self.center, self.std = kind, n, center, std
        self.rho, self.slope, self.constant, self.tolerance = rho, slope, constant, tolerance
        self.slope_tolerance = slope_tolerance


def rank_tolerance(n: int) -> float:
    """Largest ``1 - |rho|`` of ``n`` samples that is numerically zero: ``4 (n + 2) eps`` (float64 ``eps``).

    Error model: the covariance's entries are sums of ``n`` products, each with rounding error at most
    ``gamma_n ~ n eps`` relative to ``sum |dx dy|`` (recursive summation; Higham, *Accuracy and Stability of
    Numerical Algorithms*, 2nd ed., eq. 3.5), so the computed ``rho = c_xy / sqrt(c_xx c_yy)`` is off by at most
    ``~(2 n + 3) eps``; a margin of 2 covers the second-order terms. Rounding of the samples themselves (relative
    ``eps`` of each value) moves ``1 - |rho|`` at ``|rho| = 1`` only in second order (``|rho|`` is at its maximum
    there): by about ``(eps max|x| / std_x)^2``, below this while each standard deviation exceeds ``sqrt(eps / n)``
    (~1e-8) of its coordinate's largest magnitude."""
    return 4.0 * (n + 2) * np.finfo(float).eps


def ellipse(x, y, *, probability: float | None = None, sigma: float | None = None,
            names: tuple = ("x", "y")) -> dict:
    """The dispersion ellipse of samples ``(x, y)`` holding ``probability`` of a 2-D Gaussian with their mean and
    covariance, or the ``sigma`` ellipse (Mahalanobis radius ``sigma``; its probability ``1 - exp(-sigma^2/2)``).

    Returns ``center`` (2,), ``semi_axes`` (major, minor) [units of x, y], ``angle`` [rad] of the major axis from
    the x axis (in (-pi/2, pi/2]), ``k`` (the Mahalanobis radius), ``probability``, ``covariance`` (2, 2) and
    ``inside``: the fraction of the samples inside the ellipse. Non-finite pairs are left out.

    Raises :class:`DegenerateCovariance` (a ``ValueError``) when the covariance is singular: fewer than 3 finite
    samples, a constant coordinate (all values equal), or ``1 - |rho| <= rank_tolerance(n)`` (the samples on a
    line to rounding, e.g. ``x + y`` constant); its message names the coordinates by ``names``. The eigenvalues
    are those of the 2 x 2 closed form (the minor one as ``det / major``, with ``det = c_xx c_yy (1 - rho^2)``),
    accurate relative to each axis even when the axes differ by many orders of magnitude."""
    if (probability is None) == (sigma is None):
        raise ValueError("give probability or sigma")
    xy = np.stack([np.asarray(x, float), np.asarray(y, float)], axis=1)
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    k = float(sigma) if sigma is not None else math.sqrt(stats.chi2.ppf(probability, 2))
    p = float(stats.chi2.cdf(k * k, 2))
    n = xy.shape[0]
    nx, ny = names
    if n < 3:
        raise DegenerateCovariance(f"{n} finite ({nx}, {ny}) samples: a 2-D covariance needs at least 3",
                                   kind="few", n=n, center=xy.mean(axis=0) if n else np.full(2, np.nan),
                                   std=xy.std(axis=0, ddof=1) if n > 1 else np.full(2, np.nan))
    center = xy.mean(axis=0)
    constant = np.ptp(xy, axis=0) == 0
    cov = np.cov(xy.T)
    std = np.sqrt(np.diag(cov))
    std[constant] = 0.0
    if constant.all():
        raise DegenerateCovariance(f"{nx} and {ny} are both constant ({center[0]:.6g}, {center[1]:.6g}) over the "
                                   f"{n} samples: no 2-D ellipse", kind="point", n=n, center=center, std=std)
    if constant.any():
        i = int(np.argmax(constant))
        raise DegenerateCovariance(f"{names[i]} is constant ({center[i]:.6g}) over the {n} samples: no 2-D "
                                   f"ellipse ({names[1 - i]}: std {std[1 - i]:.6g})", kind="constant", n=n,
                                   center=center, std=std, constant=i)
    cxx, cyy, cxy = cov[0, 0], cov[1, 1], cov[0, 1]
    rho = float(np.clip(cxy / (std[0] * std[1]), -1.0, 1.0))
    tol = rank_tolerance(n)
    if 1.0 - abs(rho) <= tol:
        slope = float(cxy / cxx)
        slope_tol = tol + 2.0 * np.finfo(float).eps * float(np.sum(np.max(np.abs(xy), axis=0) / std))
        raise DegenerateCovariance(
            f"{nx} and {ny} are fully correlated (rho = {rho:+.15f}, within {tol:.1e} of {math.copysign(1, rho):+.0f}"
            f"): the {n} samples lie on the line {ny} = {center[1]:.6g} {'-' if slope < 0 else '+'} {abs(slope):.6g} "
            f"({nx} - {center[0]:.6g}); no 2-D ellipse", kind="line", n=n, center=center, std=std, rho=rho,
            slope=slope, tolerance=tol, slope_tolerance=slope_tol)
    half_trace, half_diff = 0.5 * (cxx + cyy), 0.5 * (cxx - cyy)
    major = half_trace + math.hypot(half_diff, cxy)
    minor = cxx * cyy * (1.0 - abs(rho)) * (1.0 + abs(rho)) / major
    u, v = (xy - center).T / std[:, None]
    m2 = (u * u - 2.0 * rho * u * v + v * v) / ((1.0 - abs(rho)) * (1.0 + abs(rho)))
    return dict(center=center, semi_axes=(k * math.sqrt(major), k * math.sqrt(minor)),
                angle=0.5 * math.atan2(2.0 * cxy, cxx - cyy), k=k, probability=p, covariance=cov,
                inside=float(np.mean(m2 <= k * k)))


def samples_for_reliability(reliability: float, confidence: float, failures: int = 0) -> int:
    """Smallest number of samples ``n`` such that observing at most ``failures`` failures shows a success
    probability of at least ``reliability`` at ``confidence``: ``P(X <= failures; n, 1 - R) <= 1 - C``
    (binomial; zero failures: ``ceil(ln(1 - C) / ln R)``)."""
    if not (0 < reliability < 1 and 0 < confidence < 1) or failures < 0:
        raise ValueError("reliability and confidence in (0, 1), failures >= 0")
    n = max(failures + 1, math.ceil(math.log(1 - confidence) / math.log(reliability)))
    while stats.binom.cdf(failures, n, 1 - reliability) > 1 - confidence:
        n += 1
    while n > failures + 1 and stats.binom.cdf(failures, n - 1, 1 - reliability) <= 1 - confidence:
        n -= 1
    return n


def report(directory, columns: Sequence[str] | None = None, *, table=None) -> str:
    """The text report of a study directory: manifest, status counts with the failed samples, statistics with
    bootstrap intervals, apsis ellipses at the last event with both apsides, and the samples needed for
    99.73 % / 90 %. ``table``: the statistics already computed (``describe(directory, columns)``), not again."""
    from .montecarlo import read_manifest

    manifest = read_manifest(directory)
    status = status_table(directory)
    n = sum(status["counts"].values())
    lines = [f"Monte Carlo study {directory}: deck {manifest['deck_name']!r} (hash {manifest['deck_hash'][:12]}…), "
             f"seed {manifest['seed']}, {n} of {manifest['samples']} samples in chunks of {manifest['chunk']}"]
    lines.append("status: " + ", ".join(f"{k}: {v}" for k, v in status["counts"].items()))
    if status["failed"]:
        shown = ", ".join(f"{s} ({why})" for s, why in status["failed"][:50])
        lines.append(f"excluded from the statistics ({len(status['failed'])} failed samples): {shown}"
                     + (" …" if len(status["failed"]) > 50 else ""))
    table = describe(directory, columns) if table is None else table
    lines.append("")
    lines.append(f"{'quantity':<40} {'n':>6} {'mean':>15} {'std':>12} " + " ".join(f"{'p' + format(q, 'g'):>15}"
                                                                                  for q in PERCENTILES))
    for name, r in table.iterrows():
        if r["n"] < 2:
            continue
        lines.append(f"{name:<40} {int(r['n']):>6} {r['mean']:>15.6g} {r['std']:>12.4g} "
                     + " ".join(f"{r[f'p{q:g}']:>15.6g}" for q in PERCENTILES))
        lines.append(f"{'  95 % bootstrap interval':<40} {'':>6} {_ci(r, 'mean'):>15} {_ci(r, 'std'):>12} "
                     + " ".join(f"{_ci(r, f'p{q:g}'):>15}" for q in PERCENTILES))
    apo = [c for c in table.index if c.endswith(".plus.apoapsis_altitude") and table.loc[c, "n"] >= 3]
    if apo:
        df = as_frame(directory)
        ok = df[df["status"] == 0]
        for c in apo[-1:]:
            lines += apsides_ellipse_lines(c.split(".")[0], ok[c], ok[c.replace("apoapsis", "periapsis")])
    lines.append(f"samples needed with zero failures for 99.73 % success at 90 % confidence: "
                 f"{samples_for_reliability(0.9973, 0.90)}")
    return "\n".join(lines)


def apsides_ellipse_lines(event: str, apoapsis, periapsis) -> list:
    """The report's lines on the t⁺ apsis altitudes [m] of ``event``: its 3-sigma and 99.73 % ellipses, or one
    line saying why there is none (:class:`DegenerateCovariance`), e.g. apoapsis + periapsis constant when the
    event fired on the semi-major axis."""
    try:
        found = [(label, ellipse(apoapsis, periapsis, names=("apoapsis", "periapsis"), **kw))
                 for label, kw in (("3-sigma (98.89 %)", dict(sigma=3.0)), ("99.73 %", dict(probability=0.9973)))]
    except DegenerateCovariance as d:
        head = f"{event} t+ apoapsis/periapsis altitude: "
        pair = np.stack([np.asarray(apoapsis, float), np.asarray(periapsis, float)])
        total = pair[:, np.all(np.isfinite(pair), axis=0)].sum(axis=0)
        if d.kind == "line" and d.rho < 0 and np.std(total, ddof=1) <= math.sqrt(2.0 * d.tolerance) * d.std[0]:
            # the sum as constant as the line is thin (its width ~ sqrt(2 (1 - |rho|)) of the spread along it)
            return [head + f"apoapsis and periapsis are fully correlated here (apoapsis + periapsis = "
                    f"{total.mean():.1f} m, std {np.std(total, ddof=1):.2g} m, i.e. a = const): no 2-D ellipse; "
                    f"{d.n} samples along the line, apoapsis std {d.std[0]:.1f} m"]
        return [head + str(d)]
    return [f"{event} t+ apoapsis/periapsis altitude {label} ellipse: center ({e['center'][0]:.1f}, "
            f"{e['center'][1]:.1f}) m, semi-axes {e['semi_axes'][0]:.1f} x {e['semi_axes'][1]:.1f} m at "
            f"{math.degrees(e['angle']):.1f} deg, holds {100 * e['inside']:.2f} % of the samples"
            for label, e in found]


def _ci(r, name):
    lo, hi = r.get(f"{name}_lo"), r.get(f"{name}_hi")
    return f"[{lo:.4g}, {hi:.4g}]" if lo is not None and np.isfinite(lo) else ""
