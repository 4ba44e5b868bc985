"""Truncated normals far out on one side (issue 24): ``jax.random.truncated_normal`` draws ``u`` between
``erf(lower / sqrt 2)`` and ``erf(upper / sqrt 2)``, which round to the same float64 beyond ~8.3 sigma, so every
draw sat on a bound. :class:`~flightsim_jax.studies.dispersions.TruncatedNormal` draws such bounds by the inverse
CDF in log space; ordinary bounds draw exactly what they drew before; the exact moments (the linear-covariance
input) hold far out too. The reference distribution is ``scipy.stats.truncnorm``; the moments' reference is
quadrature in the distance from the near bound."""

import math

import jax
import numpy as np
import pytest
from scipy import integrate, stats

from flightsim_jax import InputError
from flightsim_jax.studies import dispersions as D

N = 20_000
KS_CRITICAL = math.sqrt(-0.5 * math.log(1e-3 / 2)) / math.sqrt(N)
"""Kolmogorov-Smirnov statistic exceeded with probability 1e-3 by N draws of the true distribution (asymptotic)."""
FAR = [(9.0, 10.0), (-12.0, -10.0), (20.0, 21.0), (5.1, 6.0), (-40.0, -38.0), (37.0, 1e300), (1e3, 1e3 + 1.0)]


def _dispersion(lower, upper, sigma=1.0, mean=0.0):
    return D.TruncatedNormal("events.E1.propulsion.thrust_vac", mode="offset", sigma=sigma, mean=mean,
                             lower_sigma=lower, upper_sigma=upper)


@pytest.mark.parametrize("lower, upper", FAR)
def test_far_tail_draws_follow_the_truncated_normal(lower, upper):
    d = _dispersion(lower, upper)
    z = np.asarray(d.sample(jax.random.PRNGKey(7), (N,)))
    assert np.all((lower < z) & (z < upper)) and np.mean((z == lower) | (z == upper)) == 0.0
    assert np.unique(z).size > 0.999 * N  # a continuous distribution: no value repeated, none piled up
    if abs(lower) < 100:  # scipy's truncnorm CDF holds to ~1e-11 here (it loses the 1e3-sigma case)
        ref = stats.truncnorm(lower, upper)
        with np.errstate(over="ignore"):  # scipy squares the 1e300 bound
            ks, ref_mean, ref_var = stats.kstest(z, ref.cdf).statistic, ref.mean(), ref.var()
        mean_se = math.sqrt(ref_var / N)
        print(f"[{lower:g}, {upper:g}]: KS {ks:.4f} (critical {KS_CRITICAL:.4f}), mean {z.mean():.8f} vs "
              f"{ref_mean:.8f} ({(z.mean() - ref_mean) / mean_se:+.2f} standard errors)")
        assert ks < KS_CRITICAL and abs(z.mean() - ref_mean) < 4 * mean_se
        for q in (0.01, 0.5, 0.99):  # the empirical quantile's CDF within 4 binomial sigmas of q
            assert abs(ref.cdf(np.quantile(z, q)) - q) < 4 * math.sqrt(q * (1 - q) / N), q
    m, v = d.perturbation_moments()
    assert abs(z.mean() - m) < 4 * math.sqrt(v / N) and z.var(ddof=1) == pytest.approx(v, rel=6 * math.sqrt(2 / N))
    assert d.tail


@pytest.mark.parametrize("lower, upper", FAR[:5])
def test_tail_draws_are_the_inverse_cdf_of_their_uniforms(lower, upper):
    """Each draw inverts the truncated normal's CDF at its uniform (``u`` from the same key; mirrored, ``1 - u``,
    for bounds above 0): to 1e-9, against the ~1e-16 spacing of ``u`` and the old path's rounding."""
    key = jax.random.PRNGKey(3)
    z = np.asarray(D.tail_truncated_normal(key, lower, upper, (4000,)))
    u = np.asarray(jax.random.uniform(key, (4000,), dtype=float))
    target = 1.0 - u if lower >= 0 else u
    np.testing.assert_allclose(stats.truncnorm(lower, upper).cdf(z), target, rtol=0, atol=1e-9)


@pytest.mark.parametrize("lower, upper", [(-3.0, 3.0), (-1.0, 2.5), (-2.0, 0.0), (0.0, 1.0), (1.0, 3.0),
                                          (4.0, 5.0), (-5.0, -3.0), (-3.0, 1e300)])
def test_ordinary_bounds_draw_as_before(lower, upper):
    d = _dispersion(lower, upper, sigma=0.3, mean=0.1)
    key = jax.random.PRNGKey(11)
    before = 0.1 + 0.3 * jax.random.truncated_normal(key, lower, upper, (3, 500), dtype=float)
    np.testing.assert_array_equal(d.sample(key, (3, 500)), before)
    assert not d.tail


def test_tail_draws_run_under_jit_and_vmap():
    d = _dispersion(20.0, 21.0, sigma=2.0, mean=-1.0)
    keys = jax.random.split(jax.random.PRNGKey(5), 4)
    eager = np.stack([np.asarray(d.sample(k, (256,))) for k in keys])
    batched = jax.jit(jax.vmap(lambda k: d.sample(k, (256,))))(keys)
    np.testing.assert_allclose(batched, eager, rtol=4e-16, atol=0)
    x = np.asarray(batched)
    assert np.all((x > -1.0 + 2.0 * 20.0) & (x < -1.0 + 2.0 * 21.0))


def _reference_moments(lower, upper):
    """Mean and variance by adaptive quadrature of ``exp(-(z^2 - c^2) / 2)``, ``c`` the near bound (0 if the
    interval holds 0), in ``t = z - c``."""
    c = 0.0 if lower < 0 < upper else (lower if lower >= 0 else upper)
    lo, hi = max(lower, c - 40.0), min(upper, c + 40.0)  # exp(-40 |c|) and beyond: nothing left
    f = lambda t: math.exp(-t * (2 * c + t) / 2)  # noqa: E731
    kw = dict(epsabs=0, epsrel=2e-14, limit=400)
    z0 = integrate.quad(f, lo - c, hi - c, **kw)[0]
    m = integrate.quad(lambda t: t * f(t), lo - c, hi - c, **{**kw, "epsabs": 1e-14 * z0})[0] / z0  # ~0 if c = 0
    v = integrate.quad(lambda t: (t - m) ** 2 * f(t), lo - c, hi - c, **kw)[0] / z0
    return c + m, v


@pytest.mark.parametrize("lower, upper", [(9.0, 10.0), (-12.0, -10.0), (20.0, 21.0), (30.0, 31.0), (1e3, 1e3 + 1),
                                          (-3.0, 3.0), (-1.0, 2.5), (-1e-3, 2e-3), (0.0, 1.0)])
def test_exact_moments_far_out(lower, upper):
    """The moments the linear covariance takes
    (:meth:`~flightsim_jax.studies.dispersions.TruncatedNormal.perturbation_moments`) to 1e-12 (scipy's truncnorm
    variance, ``E z^2 - mean^2``, cancels there: 4e-9 off at [20, 21], negative at [1000, 1001])."""
    m_ref, v_ref = _reference_moments(lower, upper)
    d = _dispersion(lower, upper, sigma=0.5, mean=2.0)
    m, v = d.perturbation_moments()
    assert m == pytest.approx(2.0 + 0.5 * m_ref, rel=1e-14, abs=1e-14 * math.sqrt(v_ref))
    assert v == pytest.approx(0.25 * v_ref, rel=1e-12, abs=0)


def test_bounds_beyond_float64_resolution_are_refused():
    with pytest.raises(InputError) as info:
        _dispersion(2e4, 3e4)
    assert info.value.field == "lower_sigma" and "beyond 10000 sigma" in str(info.value)
    with pytest.raises(InputError, match=r"dispersions\[0\]\.upper_sigma"):
        D.dispersions_from_deck([dict(distribution="truncated_normal", path="events.E1.propulsion.thrust_vac",
                                      sigma=1.0, lower_sigma=-1e9, upper_sigma=-1e8)])
    assert _dispersion(-1e300, 1e300).tail is False  # two-sided: no limit
