"""Dispersion ellipses of singular covariances (issue 24): a pair on a line (``x + y`` constant, as the apsis
altitudes after an event on the semi-major axis), a constant column, too few samples. :func:`ellipse` raises
:class:`~flightsim_jax.studies.statistics.DegenerateCovariance` (never ``math domain error``), the report says why
there is no ellipse and the figures draw none. Synthetic data only: no mission is flown."""

import json
import math

import numpy as np
import pytest

from flightsim_jax.studies import statistics as S

C = 2 * 6_778_137.0 - 2 * 6_378_137.0  # apoapsis + periapsis altitude [m] of a = 6778.137 km: 800 km


def _on_the_line(n=400, seed=3):
    """Apoapsis/periapsis altitudes [m] with apo + peri == C exactly in float64: the apoapsis a multiple of
    2^-20 m, so C - apo is exact."""
    rng = np.random.default_rng(seed)
    apo = np.round((500e3 + 1.5e3 * rng.standard_normal(n)) * 2.0 ** 20) / 2.0 ** 20
    peri = C - apo
    assert np.all(apo + peri == C)
    return apo, peri


@pytest.mark.parametrize("kw", [dict(sigma=3.0), dict(probability=0.9973)])
def test_a_pair_on_a_line_has_no_ellipse(kw):
    apo, peri = _on_the_line()
    with pytest.raises(S.DegenerateCovariance, match="fully correlated") as info:
        S.ellipse(apo, peri, names=("apoapsis", "periapsis"), **kw)
    d = info.value
    assert isinstance(d, ValueError) and d.kind == "line" and d.n == apo.size
    assert 1 + d.rho <= d.tolerance == S.rank_tolerance(apo.size)
    assert abs(d.slope + 1) <= d.slope_tolerance
    assert "apoapsis" in str(d) and "periapsis" in str(d)


@pytest.mark.parametrize("seed, k, b", [(1, 1.0, 0.0), (5, 2.5, 1e3 / 3)])
def test_a_rounded_line_has_no_ellipse(seed, k, b):
    """``y = k (C - x) + b`` rounded (off the line by up to an ulp): still the line, within the rounding bounds.
    Before the fix: ``math domain error`` (seed 1: a negative eigenvalue) or a spurious minor axis (seed 5)."""
    rng = np.random.default_rng(seed)
    x = 512e3 + 900.0 * rng.standard_normal(2000)
    y = k * (C - x) + b
    with pytest.raises(S.DegenerateCovariance) as info:
        S.ellipse(x, y, sigma=3.0)
    d = info.value
    print(f"1 + rho = {1 + d.rho:.2e} (tolerance {d.tolerance:.2e}), slope {d.slope!r} ({d.slope_tolerance:.1e})")
    assert d.kind == "line" and abs(d.slope + k) <= k * d.slope_tolerance


@pytest.mark.parametrize("which", [0, 1])
def test_a_constant_column_has_no_ellipse(which):
    rng = np.random.default_rng(1)
    cols = [400e3 + 10.0 * rng.standard_normal(50), np.full(50, 0.1)]  # 0.1: its mean need not round back to it
    if which:
        cols.reverse()
    with pytest.raises(S.DegenerateCovariance, match="is constant") as info:
        S.ellipse(*cols, sigma=3.0)
    d = info.value
    assert d.kind == "constant" and d.constant == 1 - which and d.std[1 - which] == 0.0
    with pytest.raises(S.DegenerateCovariance, match="both constant") as info:
        S.ellipse(np.full(5, 3.0), np.full(5, -2.0), sigma=3.0)
    assert info.value.kind == "point"


@pytest.mark.parametrize("n", [0, 1, 2])
def test_too_few_samples_have_no_ellipse(n):
    x = np.array([1.0, 2.0, np.nan, 3.0])[:n + (n == 2)]  # two finite pairs when n == 2 (the NaN pair left out)
    with pytest.raises(S.DegenerateCovariance, match=f"{n} finite"):
        S.ellipse(x, 2 * x + np.arange(x.size), sigma=3.0)


def test_thin_and_badly_scaled_ellipses_are_exact():
    """Close to singular but not singular: axes 1e6 apart (a targeted apoapsis against a free periapsis) and a
    correlation 1 - 1e-9: the minor axis from ``det / major`` keeps its relative accuracy."""
    rng = np.random.default_rng(7)
    z = rng.standard_normal((20_000, 2))
    for sx, sy, rho in ((1e-3, 1e3, 0.3), (1e3, 1e-3, -0.5), (10.0, 20.0, 1.0 - 1e-9)):
        x = 7e5 + sx * z[:, 0]
        y = 3e5 + sy * (rho * z[:, 0] + math.sqrt(1 - rho * rho) * z[:, 1])
        e = S.ellipse(x, y, sigma=3.0)
        cov = np.cov(np.stack([x - 7e5, y - 3e5]))  # centred first: no cancellation in the reference
        w = np.linalg.eigvalsh(cov)
        ref_minor = np.linalg.det(cov) / w[1]
        np.testing.assert_allclose(e["semi_axes"], 3 * np.sqrt([w[1], ref_minor]), rtol=1e-6)
        assert 0.97 < e["inside"] < 1.0


def _study(directory, apo, peri):
    """A study directory of the layout :mod:`flightsim_jax.studies.montecarlo` writes (manifest and one Parquet
    chunk) holding the report's columns for two events; E10's apsides as given."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    n = apo.size
    rng = np.random.default_rng(11)
    (directory / "chunks").mkdir(parents=True)
    (directory / "manifest.json").write_text(json.dumps(dict(deck_name="synthetic", deck_hash="0" * 64, seed=0,
                                                              samples=n, chunk=n)))
    cols = {"sample": np.arange(n), "chunk": np.zeros(n, np.int64), "status": np.zeros(n, np.int64),
            "E9.time": 3000.0 + rng.standard_normal(n), "E9.plus.apoapsis_altitude": apo + rng.standard_normal(n),
            "E9.plus.periapsis_altitude": peri + rng.standard_normal(n),
            "E10.time": 3100.0 + rng.standard_normal(n), "E10.plus.apoapsis_altitude": apo,
            "E10.plus.periapsis_altitude": peri, "final.semi_major_axis": np.full(n, 6_778_137.0)}
    pq.write_table(pa.table(cols), directory / "chunks" / "chunk-00000.parquet")
    return directory


def test_report_says_why_there_is_no_apsides_ellipse(tmp_path):
    apo, peri = _on_the_line(n=60)
    text = S.report(_study(tmp_path / "study", apo, peri))
    print(text)
    line = next(s for s in text.splitlines() if s.startswith("E10 t+ apoapsis/periapsis"))
    assert "apoapsis and periapsis are fully correlated here" in line and "a = const" in line
    assert "no 2-D ellipse" in line and f"{C:.1f} m" in line
    assert "samples needed with zero failures" in text


def test_apsides_lines_name_a_constant_apoapsis():
    rng = np.random.default_rng(2)
    (line,) = S.apsides_ellipse_lines("MECO", np.full(20, 2e6), 185e3 + 50 * rng.standard_normal(20))
    assert line.startswith("MECO t+ apoapsis/periapsis altitude: apoapsis is constant") and "no 2-D ellipse" in line
    lines = S.apsides_ellipse_lines("E5", *rng.standard_normal((2, 50)) * 1e3 + 2e5)
    assert len(lines) == 2 and all("ellipse: center" in s for s in lines)


def test_no_ellipse_figure_over_a_degenerate_cloud(tmp_path):
    """The apsides on a line (E10 fired on the semi-major axis) draw no ellipse figure, only the insertion figures
    (the cloud as it is); before the change ``apsides_ellipse.png`` was written with the reason in place of the
    ellipse. E9's apsides, not on a line, keep theirs."""
    pytest.importorskip("matplotlib")
    from flightsim_jax.studies import plots
    from flightsim_jax.studies.montecarlo import load_dataset

    df = load_dataset(_study(tmp_path / "study", *_on_the_line(n=60)))
    names = {p.name for p in plots.write_figures(df, tmp_path / "line", event="E10", scatter=0)}
    assert "apsides_ellipse.png" not in names and {"targets.png", "insertion.png"} <= names
    names = {p.name for p in plots.write_figures(df, tmp_path / "e9", event="E9", scatter=0)}
    assert "apsides_ellipse.png" in names
