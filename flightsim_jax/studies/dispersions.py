"""Dispersions of a Monte Carlo study: distributions over deck inputs named by their deck paths (DESIGN 7).

A dispersion names one deck input (``path``; several for :class:`MultivariateNormal`) and a distribution of a
perturbation ``x``; its ``mode`` says how ``x`` acts on the deck's nominal value ``v0`` (deck units, e.g. degrees
for ``*_deg`` keys):

* ``"offset"`` (absolute): ``v = v0 + x`` [deck units];
* ``"scale"`` (relative): ``v = v0 (1 + x)`` [-] — except :class:`LogNormal`, whose draw is the factor itself:
  ``v = v0 f`` with ``f = exp(mu + sigma z)``, and ``v = v0 + f`` in offset mode;
* ``"value"``: ``v = x`` (e.g. a :class:`Choice` among alternative values).

An array-valued input gets independent draws per element, or one draw for all elements with ``shared = True``
(e.g. a drag-coefficient table scaled as a whole; a 2-D table's values, ``(n1, n2)``, likewise).
:class:`GaussMarkovProfile` perturbs a 1-D table's values with an exponentially correlated (first-order
Gauss-Markov) random profile over its breakpoints, e.g. a density factor over altitude:
``cov(x_i, x_j) = sigma^2 exp(-|h_i - h_j| / L)`` (Justus & Leslie, NASA/TM-2008-215224, the correlated-perturbation
model of Earth-GRAM).

Sampling (:func:`draw`): sample ``i`` of a study with root ``seed`` draws from ``fold_in(PRNGKey(seed), i)``, and
each dispersion from ``fold_in(that, h)`` with ``h`` a stable hash (SHA-256) of its path(s) — not its position in
the list — so a sample is reproducible alone, in any chunk, on any device count, and adding or removing a
dispersion changes no other's draws. The trajectory's own key (``Program.key``, the sensors' noise, DESIGN 8) is
``fold_in(fold_in(PRNGKey(seed), i), TRAJECTORY_KEY)`` (:func:`sample_key`): another branch of the same sample key,
so each sample flies its own noise realisation, reproducible the same ways, and independent of the dispersions.
Truncated normals are drawn by inverse-CDF sampling: exact, never clipped, no rejection loop to run out
(``jax.random.truncated_normal``, or, for bounds far out on one side, the inverse CDF in log space:
:func:`tail_truncated_normal`).

In a deck (``[[dispersions]]``, parsed by :func:`dispersions_from_deck`)::

    [[dispersions]]
    path = "events.E1.propulsion.thrust_vac"
    distribution = "normal"          # normal | uniform | truncated_normal | lognormal | choice
    mode = "scale"                   #   | multivariate_normal | gauss_markov
    three_sigma = 0.02               # or sigma; mean (default 0)
"""

import dataclasses
import hashlib
import math
import typing
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erfcx, ndtri

from .._checks import InputError, deck_error, did_you_mean
from ..mission.build import SECOND_BREAKPOINTS
from .paths import Resolution, deck_value, resolve

MODES = ("offset", "scale", "value")


def _fail(name, problem):
    raise InputError(f"{name}: {problem}", field=name, problem=problem)


def _finite(name, x):
    number = isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))
    if not number or not np.isfinite(x):
        _fail(name, f"expected a finite number, got {x!r}")
    return float(x)


def _positive(name, x):
    if _finite(name, x) <= 0.0:
        _fail(name, f"expected a number > 0, got {x!r}")
    return float(x)


def _path(name, p):
    if not isinstance(p, str) or not p:
        _fail(name, f"expected a deck path string, got {p!r}")
    return p


def path_hash(paths: Sequence[str]) -> int:
    """Stable 32-bit key of a dispersion: the first 4 bytes of SHA-256 of its paths joined by newlines."""
    return int.from_bytes(hashlib.sha256("\n".join(paths).encode()).digest()[:4], "little")


@dataclasses.dataclass(frozen=True)
class Dispersion:
    """Base: one deck path, a mode and (for array inputs) whether one draw serves all elements."""

    path: str
    mode: str = "scale"
    shared: bool = False

    def __post_init__(self):
        _path("path", self.path)
        if self.mode not in MODES:
            _fail("mode", f"unknown mode {self.mode!r} (expected one of {list(MODES)}){did_you_mean(self.mode, MODES)}")
        if not isinstance(self.shared, (bool, np.bool_)):
            _fail("shared", f"expected true or false, got {self.shared!r}")

    @property
    def paths(self) -> tuple:
        return (self.path,)

    def sample(self, key, shape) -> jax.Array:
        """Draws of the perturbation ``x`` [mode units] of this shape."""
        raise NotImplementedError

    def _draws(self, key, nominal):
        shape = () if self.shared else nominal.shape
        return jnp.broadcast_to(self.sample(key, shape), nominal.shape)

    MULTIPLICATIVE: typing.ClassVar[bool] = False
    """Whether ``x`` is a factor (``v = v0 x`` in scale mode) rather than a relative change (``v = v0 (1 + x)``)."""

    def values(self, key, nominals, extra=None) -> tuple:
        """The dispersed values of this dispersion's paths (deck units), one per path."""
        (v0,) = nominals
        return (_combine(self.mode, v0, self._draws(key, v0), multiplicative=self.MULTIPLICATIVE),)

    def perturbation_moments(self) -> tuple:
        """Exact mean and variance of the perturbation ``x`` [mode units]."""
        raise NotImplementedError

    def value_moments(self, v0, extra=None) -> tuple:
        """Exact mean and covariance of the dispersed values (deck units) of the elements of ``v0`` (the nominal,
        flattened): independent elements, or one draw shared by all (``shared``)."""
        m, var = self.perturbation_moments()
        n = v0.size
        cov_x = var * (np.ones((n, n)) if self.shared else np.eye(n))
        return _combine_moments(self.mode, v0, np.full(n, m), cov_x, self.MULTIPLICATIVE)


def _combine(mode, v0, x, multiplicative):
    if mode == "value":
        return jnp.broadcast_to(x, jnp.shape(v0)).astype(float)
    if mode == "offset":
        return v0 + x
    return v0 * x if multiplicative else v0 * (1.0 + x)


def _combine_moments(mode, v0, mean_x, cov_x, multiplicative):
    """Mean and covariance of the values from those of ``x``, by :func:`_combine`'s rule."""
    if mode == "value":
        return mean_x, cov_x
    if mode == "offset":
        return v0 + mean_x, cov_x
    return (v0 * mean_x if multiplicative else v0 * (1.0 + mean_x)), v0[:, None] * cov_x * v0[None, :]


@dataclasses.dataclass(frozen=True)
class Normal(Dispersion):
    """``x ~ N(mean, sigma^2)``."""

    sigma: float = 0.0
    mean: float = 0.0

    def __post_init__(self):
        super().__post_init__()
        _positive("sigma", self.sigma)
        _finite("mean", self.mean)

    def sample(self, key, shape):
        return self.mean + self.sigma * jax.random.normal(key, shape, dtype=float)

    def perturbation_moments(self):
        return self.mean, self.sigma ** 2


@dataclasses.dataclass(frozen=True)
class Uniform(Dispersion):
    """``x ~ U(low, high)``."""

    low: float = -1.0
    high: float = 1.0

    def __post_init__(self):
        super().__post_init__()
        if _finite("low", self.low) >= _finite("high", self.high):
            _fail("high", f"expected high > low, got low = {self.low!r}, high = {self.high!r}")

    def sample(self, key, shape):
        return jax.random.uniform(key, shape, dtype=float, minval=self.low, maxval=self.high)

    def perturbation_moments(self):
        return 0.5 * (self.low + self.high), (self.high - self.low) ** 2 / 12.0


ERF_STEPS_MIN = 2.0 ** 32
"""Fewest float64 values of ``erf(z / sqrt 2)`` between the bounds for ``jax.random.truncated_normal``'s draws.

It draws ``u`` uniform between ``erf(lower / sqrt 2)`` and ``erf(upper / sqrt 2)`` and returns ``sqrt 2
erfinv(u)``: with both bounds on one side, where ``erf`` nears +-1, ``u`` takes only the float64 values between
the two (spacing ``2^-53`` below 1), so the conditional CDF of its draws is off by up to about one spacing over the
interval's mass, ``1 / steps``. At 2^32 steps that is 2.3e-10, below what any Monte Carlo sample resolves (its
Kolmogorov-Smirnov statistic ~ 1 / sqrt(n)); with fewer (one-sided bounds beyond ~5.03 sigma for a wide interval,
and beyond ~8.3 sigma no step at all: every draw on a bound) :func:`tail_truncated_normal` draws instead."""
MAX_ONE_SIDED_SIGMA = 1e4
"""Largest near bound [sigmas] of a one-sided truncation: there the conditional distribution's width (~1 / |bound|)
is resolved by float64 ``z`` (spacing ~|bound| eps) and by the log-space CDF (error ~bound^2 eps / 2 in
``log Phi``) to about bound^2 eps = 2e-8 of itself; further out the draws would be rounding noise."""


def erf_steps(lower: float, upper: float) -> float:
    """Number of float64 values of ``erf(z / sqrt 2)`` between ``lower < upper`` (bounds [sigmas]): the
    resolution of ``jax.random.truncated_normal``'s draws; ``inf`` when the interval holds 0."""
    if lower < 0.0 < upper:
        return math.inf
    a, b = sorted((abs(lower), abs(upper)))
    r = math.sqrt(0.5)
    mass = math.erfc(a * r) - math.erfc(b * r) if a > 1.0 else math.erf(b * r) - math.erf(a * r)
    return mass / math.ulp(math.nextafter(math.erf(b * r), 0.0))


def _log_ndtr(z):
    """``log Phi(z)`` for ``z <= 0``, to a few ulps (``erfcx`` keeps the relative precision where ``Phi``
    underflows)."""
    return jnp.log(0.5 * erfcx(-z * math.sqrt(0.5))) - 0.5 * z * z


def _ndtri_log(log_p, newton=2):
    """``z <= 0`` with ``log Phi(z) = log_p`` (``log_p <= log 1/2``): ``ndtri(exp(log_p))``, or where ``exp``
    underflows the asymptotic ``z^2 = t - log(2 pi t)``, ``t = -2 log_p`` (``log Phi(z) ~ -z^2/2 - log(-z sqrt(2
    pi))``), then ``newton`` Newton steps on ``log Phi`` (concave: after the first step the iterates rise
    monotonically to the root; each step uses ``1 / (log Phi)' = Phi / phi = sqrt(pi / 2) erfcx(-z / sqrt 2)``)."""
    t = -2.0 * log_p
    deep = log_p < -700.0
    z = jnp.where(deep, -jnp.sqrt(jnp.maximum(t - jnp.log(2.0 * math.pi * t), 1.0)),
                  ndtri(jnp.exp(jnp.where(deep, -700.0, log_p))))
    for _ in range(newton):
        z = z - (_log_ndtr(z) - log_p) * (math.sqrt(0.5 * math.pi) * erfcx(-z * math.sqrt(0.5)))
    return z


def tail_truncated_normal(key, lower: float, upper: float, shape) -> jax.Array:
    """Draws of ``z ~ N(0, 1)`` conditioned on ``lower < z < upper`` (Python floats, both on one side of 0), by
    the inverse CDF in log space: mirrored (``z -> -z``) into the lower tail, where ``Phi`` keeps its relative
    precision; ``u`` uniform in [0, 1), ``log p = log(Phi(lo) (1 - u) + Phi(hi) u)`` (``logaddexp``), ``z =
    Phi^-1(p)`` from ``log p`` (:func:`_ndtri_log`). Accurate to a few ulps of ``log p``, i.e. ``z`` to about
    ``|z| eps``, far out in the tail where ``erf`` has rounded to +-1. Traceable (jit, vmap)."""
    if not (lower < upper and (upper <= 0.0 or lower >= 0.0)):
        raise ValueError(f"expected lower < upper on one side of 0, got {lower!r}, {upper!r}")
    flip = lower >= 0.0
    lo, hi = (-upper, -lower) if flip else (lower, upper)
    log_lo, log_hi = _log_ndtr(jnp.asarray(lo, float)), _log_ndtr(jnp.asarray(hi, float))
    u = jax.random.uniform(key, shape, dtype=float)
    z = _ndtri_log(jnp.logaddexp(log_lo + jnp.log1p(-u), log_hi + jnp.log(u)))
    z = jnp.clip(z, np.nextafter(lo, np.inf), np.nextafter(hi, -np.inf))
    return -z if flip else z


def _truncated_normal_moments(lower: float, upper: float, nodes: int = 64) -> tuple:
    """Mean and variance of ``z ~ N(0, 1)`` conditioned on ``lower < z < upper`` (Gauss-Legendre quadrature in
    ``t = |z| - c``, ``c`` the bound nearest 0 (0 when the interval holds 0), where the density is ``exp(-c t -
    t^2 / 2)``: no cancellation however far out; cut where it falls below ``e^-40`` of its peak, so the leftover
    mass is below 1e-17 relative; the integrand's exponent spans at most 40 over the rule's interval, where 64 nodes
    are exact to rounding). Variance from the centred second moment."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    if lower < 0.0 < upper:
        lo, hi = max(lower, -math.sqrt(80.0)), min(upper, math.sqrt(80.0))
        z = 0.5 * (hi - lo) * x + 0.5 * (hi + lo)
        g = w * np.exp(-0.5 * z * z)
        mean = float(g @ z / g.sum())
        return mean, float(g @ (z - mean) ** 2 / g.sum())
    sign = 1.0 if lower >= 0.0 else -1.0
    c, far = sorted((abs(lower), abs(upper)))
    width = min(far - c, 80.0 / (c + math.sqrt(c * c + 80.0)))  # c t + t^2 / 2 = 40
    t = 0.5 * width * (x + 1.0)
    g = w * np.exp(-c * t - 0.5 * t * t)
    m = float(g @ t / g.sum())
    return sign * (c + m), float(g @ (t - m) ** 2 / g.sum())


@dataclasses.dataclass(frozen=True)
class TruncatedNormal(Dispersion):
    """``x = mean + sigma z``, ``z ~ N(0, 1)`` conditioned on ``lower_sigma < z < upper_sigma`` (bounds in sigmas).

    Drawn by the inverse CDF (exact; the rejected tail mass is never piled on the bounds):
    ``jax.random.truncated_normal``, or :func:`tail_truncated_normal` where that would round (fewer than
    :data:`ERF_STEPS_MIN` steps of ``erf`` between the bounds). One-sided bounds beyond
    :data:`MAX_ONE_SIDED_SIGMA` are refused."""

    sigma: float = 0.0
    mean: float = 0.0
    lower_sigma: float = -3.0
    upper_sigma: float = 3.0

    def __post_init__(self):
        super().__post_init__()
        _positive("sigma", self.sigma)
        _finite("mean", self.mean)
        if _finite("lower_sigma", self.lower_sigma) >= _finite("upper_sigma", self.upper_sigma):
            _fail("upper_sigma", f"expected upper_sigma > lower_sigma, got lower_sigma = {self.lower_sigma!r}, "
                  f"upper_sigma = {self.upper_sigma!r}")
        near = "lower_sigma" if self.lower_sigma >= 0.0 else "upper_sigma" if self.upper_sigma <= 0.0 else None
        if near is not None and abs(getattr(self, near)) > MAX_ONE_SIDED_SIGMA:
            _fail(near, f"both bounds on one side and {near} = {getattr(self, near)!r} is beyond "
                  f"{MAX_ONE_SIDED_SIGMA:g} sigma, where float64 cannot resolve the truncated distribution's width "
                  "(~1/|bound| sigma); disperse that value with a uniform or normal distribution instead")

    @property
    def tail(self) -> bool:
        """Whether draws take :func:`tail_truncated_normal` (bounds far out on one side) rather than
        ``jax.random.truncated_normal``."""
        return erf_steps(self.lower_sigma, self.upper_sigma) < ERF_STEPS_MIN

    def perturbation_moments(self) -> tuple:
        """Exact mean and variance of ``x`` [mode units]: quadrature in the distance from the near bound, exact far
        out in a tail."""
        m, v = _truncated_normal_moments(float(self.lower_sigma), float(self.upper_sigma))
        return self.mean + self.sigma * m, self.sigma ** 2 * v

    def sample(self, key, shape):
        if self.tail:
            z = tail_truncated_normal(key, float(self.lower_sigma), float(self.upper_sigma), shape)
        else:
            z = jax.random.truncated_normal(key, self.lower_sigma, self.upper_sigma, shape, dtype=float)
        return self.mean + self.sigma * z


@dataclasses.dataclass(frozen=True)
class LogNormal(Dispersion):
    """A log-normal factor ``f = exp(mu + sigma z)``, ``z ~ N(0, 1)`` (median ``exp(mu)``): ``v = v0 f`` in scale mode
    (``v = v0 + f`` in offset mode, ``v = f`` in value mode)."""

    sigma: float = 0.0
    mu: float = 0.0

    def __post_init__(self):
        super().__post_init__()
        _positive("sigma", self.sigma)
        _finite("mu", self.mu)

    MULTIPLICATIVE: typing.ClassVar[bool] = True

    def sample(self, key, shape):
        return jnp.exp(self.mu + self.sigma * jax.random.normal(key, shape, dtype=float))

    def perturbation_moments(self):
        mean = np.exp(self.mu + self.sigma ** 2 / 2)
        return mean, (np.exp(self.sigma ** 2) - 1.0) * np.exp(2 * self.mu + self.sigma ** 2)


@dataclasses.dataclass(frozen=True)
class Choice(Dispersion):
    """``x`` one of ``choices`` with probabilities ``weights`` (normalised; equal when not given)."""

    choices: tuple = ()
    weights: tuple | None = None

    def __post_init__(self):
        super().__post_init__()
        if not isinstance(self.choices, (tuple, list)) or not self.choices:
            _fail("choices", f"expected a non-empty array of numbers, got {self.choices!r}")
        object.__setattr__(self, "choices", tuple(_finite(f"choices[{i}]", c) for i, c in enumerate(self.choices)))
        if self.weights is not None:
            if not isinstance(self.weights, (tuple, list)) or len(self.weights) != len(self.choices):
                _fail("weights", f"expected {len(self.choices)} weights (one per choice), got {self.weights!r}")
            w = tuple(_finite(f"weights[{i}]", x) for i, x in enumerate(self.weights))
            if min(w) < 0 or sum(w) <= 0:
                _fail("weights", f"expected non-negative weights with a positive sum, got {list(w)}")
            object.__setattr__(self, "weights", w)

    def probabilities(self) -> np.ndarray:
        w = np.ones(len(self.choices)) if self.weights is None else np.asarray(self.weights)
        return w / w.sum()

    def sample(self, key, shape):
        return jax.random.choice(key, jnp.asarray(self.choices), shape, p=jnp.asarray(self.probabilities()))

    def perturbation_moments(self):
        p, c = self.probabilities(), np.asarray(self.choices)
        mean = float(p @ c)
        return mean, float(p @ (c - mean) ** 2)


def _matrix(name, value, n):
    try:
        m = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        _fail(name, f"expected a {n} x {n} array of numbers, got {value!r}")
    if m.shape != (n, n) or not np.all(np.isfinite(m)):
        _fail(name, f"expected a finite {n} x {n} matrix (one row per element of the paths), got shape {m.shape}")
    return m


@dataclasses.dataclass(frozen=True)
class MultivariateNormal:
    """``x ~ N(means, S R S)`` over the elements of several paths (in order), ``S = diag(sigmas)``, ``R`` the
    correlation matrix (symmetric, unit diagonal, positive definite); drawn as ``means + S L z``, ``R = L L^T``."""

    paths: tuple
    sigmas: tuple
    correlation: tuple
    means: tuple | None = None
    mode: str = "scale"

    def __post_init__(self):
        if not isinstance(self.paths, (tuple, list)) or len(self.paths) < 1:
            _fail("paths", f"expected an array of deck paths, got {self.paths!r}")
        object.__setattr__(self, "paths", tuple(_path(f"paths[{i}]", p) for i, p in enumerate(self.paths)))
        if self.mode not in MODES:
            _fail("mode", f"unknown mode {self.mode!r} (expected one of {list(MODES)}){did_you_mean(self.mode, MODES)}")
        if not isinstance(self.sigmas, (tuple, list)) or not self.sigmas:
            _fail("sigmas", f"expected an array of numbers > 0, got {self.sigmas!r}")
        object.__setattr__(self, "sigmas", tuple(_positive(f"sigmas[{i}]", s) for i, s in enumerate(self.sigmas)))
        n = len(self.sigmas)
        means = (0.0,) * n if self.means is None else self.means
        if not isinstance(means, (tuple, list)) or len(means) != n:
            _fail("means", f"expected {n} numbers (one per sigma), got {self.means!r}")
        object.__setattr__(self, "means", tuple(_finite(f"means[{i}]", m) for i, m in enumerate(means)))
        r = _matrix("correlation", self.correlation, n)
        if not np.array_equal(r, r.T):
            _fail("correlation", "not symmetric")
        if not np.all(np.diag(r) == 1.0):
            _fail("correlation", f"the diagonal must be 1 (got {np.diag(r).tolist()})")
        if np.any(np.abs(r) > 1.0):
            _fail("correlation", "correlations must lie in [-1, 1]")
        try:
            np.linalg.cholesky(r)
        except np.linalg.LinAlgError:
            _fail("correlation", f"not positive definite (eigenvalues {np.round(np.linalg.eigvalsh(r), 6).tolist()})")
        object.__setattr__(self, "correlation", tuple(tuple(float(x) for x in row) for row in r))

    def factor(self) -> np.ndarray:
        """``S L`` (lower triangular): ``x = means + (S L) z``."""
        return np.asarray(self.sigmas)[:, None] * np.linalg.cholesky(np.asarray(self.correlation))

    def values(self, key, nominals, extra):
        z = jax.random.normal(key, (len(self.sigmas),), dtype=float)
        x = jnp.asarray(self.means) + jnp.asarray(extra) @ z
        out, start = [], 0
        for v0 in nominals:
            size = int(np.prod(jnp.shape(v0)))
            out.append(_combine(self.mode, v0, x[start:start + size].reshape(jnp.shape(v0)), multiplicative=False))
            start += size
        return tuple(out)

    def value_moments(self, v0, extra):
        """Exact mean and covariance of the dispersed values (deck units) of every element of the paths, ``v0``
        their nominals flattened in order, ``extra`` the factor ``S L``."""
        factor = np.asarray(extra)
        return _combine_moments(self.mode, v0, np.asarray(self.means), factor @ factor.T, False)


@dataclasses.dataclass(frozen=True)
class GaussMarkovProfile(Dispersion):
    """A correlated random profile over a table's breakpoints (``path = "tables.NAME.values"``): ``x_i`` jointly
    normal with ``cov(x_i, x_j) = sigma^2 exp(-|h_i - h_j| / correlation_length)`` (``h`` the breakpoints, e.g.
    altitude [m]; ``correlation_length`` in the breakpoints' units), drawn as ``L z`` with ``L`` its Cholesky
    factor. A table of vector values (a wind profile's north, east, down components, values ``(n, k)``) gets one
    such profile per component, independent of the others."""

    sigma: float = 0.0
    correlation_length: float = 0.0

    def __post_init__(self):
        super().__post_init__()
        _positive("sigma", self.sigma)
        _positive("correlation_length", self.correlation_length)
        if self.shared:
            _fail("shared", "a profile draws one value per breakpoint; shared does not apply")

    def factor(self, breakpoints) -> np.ndarray:
        h = np.asarray(breakpoints, dtype=float)
        cov = self.sigma ** 2 * np.exp(-np.abs(h[:, None] - h[None, :]) / self.correlation_length)
        return np.linalg.cholesky(cov)

    def values(self, key, nominals, extra):
        (v0,) = nominals
        x = jnp.asarray(extra) @ jax.random.normal(key, jnp.shape(v0), dtype=float)
        return (_combine(self.mode, v0, x, multiplicative=False),)

    def value_moments(self, v0, extra):
        """Exact mean and covariance of the profile's values (deck units, flattened row by row), ``extra`` its
        Cholesky factor."""
        factor = np.asarray(extra)
        components = v0.size // factor.shape[0]
        cov = np.kron(factor @ factor.T, np.eye(components))
        return _combine_moments(self.mode, v0, np.zeros(v0.size), cov, False)


DISTRIBUTIONS = {"normal": Normal, "uniform": Uniform, "truncated_normal": TruncatedNormal, "lognormal": LogNormal,
                 "choice": Choice, "multivariate_normal": MultivariateNormal, "gauss_markov": GaussMarkovProfile}
"""Deck name (``distribution = ...``) -> dispersion class."""

_TUPLES = ("choices", "weights", "paths", "sigmas", "means", "correlation")


def dispersions_from_deck(entries) -> tuple:
    """``[[dispersions]]`` tables -> dispersion objects (a dispersion object among them is kept as it is); errors
    name ``dispersions[i].KEY``.

    Keys: ``distribution``, ``path`` (``paths`` for multivariate_normal), ``mode``, ``shared``, and the
    distribution's fields (see each class); ``three_sigma`` (``three_sigmas``) may stand for ``sigma / 3``
    (``sigmas / 3``).
    """
    if not isinstance(entries, (list, tuple)):
        raise deck_error("dispersions", f"expected an array of tables ([[dispersions]]), got {entries!r}")
    out = []
    for i, entry in enumerate(entries):
        where = f"dispersions[{i}]"
        if isinstance(entry, (Dispersion, MultivariateNormal)):
            out.append(entry)
            continue
        if not isinstance(entry, dict):
            raise deck_error(where, f"expected a table, got {entry!r}")
        entry = dict(entry)
        name = entry.pop("distribution", None)
        if name is None:
            raise deck_error(f"{where}.distribution", f"missing (one of {sorted(DISTRIBUTIONS)})")
        if not isinstance(name, str) or name not in DISTRIBUTIONS:
            raise deck_error(f"{where}.distribution", f"unknown distribution {name!r} (expected one of "
                             f"{sorted(DISTRIBUTIONS)}){did_you_mean(name, DISTRIBUTIONS)}")
        cls = DISTRIBUTIONS[name]
        given_as = {}  # sigma -> three_sigma where the deck gave the 3-sigma value (errors name the deck key)
        for short, full in (("three_sigma", "sigma"), ("three_sigmas", "sigmas")):
            if short in entry:
                if full in entry:
                    raise deck_error(f"{where}.{short}", f"give {short} or {full}, not both")
                value = entry.pop(short)
                try:
                    entry[full] = ([float(v) / 3.0 for v in value] if isinstance(value, list) else float(value) / 3.0)
                except (TypeError, ValueError):
                    raise deck_error(f"{where}.{short}", f"expected numbers, got {value!r}") from None
                given_as[full] = short
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for full, short in (("sigma", "three_sigma"), ("sigmas", "three_sigmas")):
            if full in fields and full not in entry:
                raise deck_error(f"{where}.{full}", f"missing (give {where}.{full} or {where}.{short})")
        allowed = {f.name for f in dataclasses.fields(cls)}
        for key in entry:
            if key not in allowed:
                raise deck_error(f"{where}.{key}", f"unknown key of a {name} dispersion (allowed: "
                                 f"{sorted(allowed | {'distribution'})}){did_you_mean(key, allowed)}")
        required = "paths" if cls is MultivariateNormal else "path"
        if required not in entry:
            raise deck_error(f"{where}.{required}", "missing")
        kwargs = {k: (tuple(tuple(r) if isinstance(r, list) else r for r in v) if isinstance(v, list) and k in _TUPLES
                      else v) for k, v in entry.items()}
        try:
            out.append(cls(**kwargs))
        except InputError as e:
            name, _, rest = str(e.field).partition("[")
            key = given_as.get(name, name) + (f"[{rest}" if rest else "")
            problem = e.problem if name not in given_as else f"{e.problem} ({key} / 3)"
            raise deck_error(f"{where}.{key}", problem) from None
        except TypeError as e:  # a missing required field of the class
            raise deck_error(where, str(e)) from None
    return tuple(out)


# --- a set of dispersions bound to a deck: resolved paths, nominal values, sampling ------------------


class DispersionSet(eqx.Module):
    """Dispersions bound to a deck (:func:`prepare`): every path resolved, nominal values known.

    ``paths`` (static) lists every dispersed path, in dispersion order; :func:`draw` returns one value array per
    path, in that order, ready for ``resolution.apply(program, values)``."""

    dispersions: tuple = eqx.field(static=True)
    paths: tuple = eqx.field(static=True)
    slices: tuple = eqx.field(static=True)  # per dispersion: (first, stop) into paths
    keys: tuple = eqx.field(static=True)  # per dispersion: path_hash
    nominal: tuple  # per path: deck-unit nominal value
    extra: tuple  # per dispersion: its sampling factor (S L), or a dummy
    resolution: Resolution

    def columns(self) -> list:
        """Dataset column names of every dispersed element: the path, with ``[i]`` per element of an array."""
        cols = []
        for p, v in zip(self.paths, self.nominal):
            size = int(np.size(v))
            cols += [p] if np.ndim(v) == 0 else [f"{p}[{i}]" for i in range(size)]
        return cols


def _check_profile_path(spec, where, path):
    """A :class:`GaussMarkovProfile` runs over the breakpoints of a 1-D shared table: ``path`` must be
    ``tables.NAME.values`` of a table without ``breakpoints_2`` (checked before any path is resolved)."""
    parts = path.split(".")
    if len(parts) != 3 or parts[0] != "tables" or parts[2] != "values" or parts[1] not in spec.tables:
        raise deck_error(where, f"a gauss_markov profile disperses a table's values (tables.NAME.values), got {path!r}")
    table = spec.tables[parts[1]]
    second = [k for k in SECOND_BREAKPOINTS if isinstance(table, dict) and k in table]
    if second:
        raise deck_error(where, f"a gauss_markov profile runs over one table variable; {path} belongs to a 2-D "
                         f"table (tables.{parts[1]}.{second[0]} is given): disperse it elementwise (normal, "
                         "uniform, ...) or as a whole (shared = true)")


def check(spec, dispersions=None) -> tuple:
    """Parse ``dispersions`` (default: the deck's ``spec.dispersions``: its ``[[dispersions]]`` tables, or dispersion
    objects) and check them against the deck without building anything: each a well-formed dispersion, no path
    dispersed twice, a Gauss-Markov profile over a 1-D table's values (or vectors), every path a numeric value the
    deck gives, a multivariate normal's sigmas one per element. Raises :class:`InputError`
    naming ``dispersions[i]``; returns the dispersions and their paths' deck values. What only resolving the paths
    shows (a path feeding an integer field, or nothing) is :func:`prepare`'s. ``flightsim validate`` runs this."""
    dispersions = dispersions_from_deck(tuple(spec.dispersions if dispersions is None else dispersions))
    seen = {}
    for i, d in enumerate(dispersions):
        for p in d.paths:
            if p in seen:
                raise deck_error(f"dispersions[{i}].path", f"{p!r} is already dispersed by dispersions[{seen[p]}]")
            seen[p] = i
    for i, d in enumerate(dispersions):
        if isinstance(d, GaussMarkovProfile):
            _check_profile_path(spec, f"dispersions[{i}].path", d.path)
    values = []
    for i, d in enumerate(dispersions):
        try:
            values.append([np.asarray(deck_value(spec, p), dtype=float) for p in d.paths])
        except InputError as e:
            raise InputError(f"dispersions[{i}].path: {e}", field=e.field, problem=e.problem) from None
        size = sum(v.size for v in values[-1])
        if isinstance(d, MultivariateNormal) and size != len(d.sigmas):
            raise deck_error(f"dispersions[{i}].sigmas", f"expected {size} sigmas (the elements of {list(d.paths)}), "
                             f"got {len(d.sigmas)}")
        if isinstance(d, GaussMarkovProfile) and values[-1][0].ndim not in (1, 2):
            raise deck_error(f"dispersions[{i}].path", "a gauss_markov profile needs a 1-D table of one value (or one "
                             f"vector) per breakpoint; {d.path} has shape {values[-1][0].shape}")
        if path_hash(d.paths) == TRAJECTORY_KEY:  # a 1 in 2^32 collision with the trajectory key's branch
            raise deck_error(f"dispersions[{i}].path", f"{list(d.paths)} hash to the trajectory key's branch; "
                             "rename or reorder the paths")
    return dispersions, values


def prepare(spec, dispersions=None, program=None) -> DispersionSet:
    """Bind ``dispersions`` (default: the deck's ``spec.dispersions``) to ``spec``: check them (:func:`check`),
    resolve every path (the resolver refuses unknown, static or integer fields, naming the path), compute sampling
    factors. All before any compile. Raises :class:`InputError` naming ``dispersions[i]``."""
    dispersions, _ = check(spec, dispersions)
    paths, slices, owner_of = [], [], {}
    for i, d in enumerate(dispersions):
        slices.append((len(paths), len(paths) + len(d.paths)))
        paths += d.paths
        owner_of.update((p, i) for p in d.paths)
    try:
        resolution = resolve(spec, paths, program)
    except InputError as e:
        owner = next((i for p, i in owner_of.items() if e.field and str(e.field).startswith(p)), None)
        raise InputError(f"dispersions[{owner}].path: {e}" if owner is not None else str(e),
                         field=e.field, problem=e.problem) from None
    nominal = tuple(np.asarray(v, dtype=float) for v in resolution.nominal)
    extra = []
    for d in dispersions:
        if isinstance(d, MultivariateNormal):
            extra.append(d.factor())
        elif isinstance(d, GaussMarkovProfile):
            extra.append(d.factor(deck_value(spec, f"tables.{d.path.split('.')[1]}.breakpoints")))
        else:
            extra.append(np.zeros(0))
    return DispersionSet(dispersions, tuple(paths), tuple(slices), tuple(path_hash(d.paths) for d in dispersions),
                         nominal, tuple(extra), resolution)


TRAJECTORY_KEY = path_hash(("program.key",))
"""The branch of a sample's key that its trajectory's key (``Program.key``) is folded from: the hash of a name no
deck path can take (deck paths start ``events.``, ``initial.`` or ``tables.``)."""


def sample_key(seed, index) -> jax.Array:
    """``Program.key`` of sample ``index`` of the study with root ``seed`` (raw uint32 key data, (2,)):
    ``fold_in(fold_in(PRNGKey(seed), index), TRAJECTORY_KEY)``. Traceable."""
    return jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), index), jnp.uint32(TRAJECTORY_KEY))


def sample_program(resolution, program, values, key):
    """The Program one sample flies: the dispersed ``values`` (deck units, one array per path of ``resolution``)
    applied, and ``key`` (its :func:`sample_key`) as its trajectory key, the key its sensors' noise is drawn from.
    A Monte Carlo sample, its re-flight and its batched retargeting all fly this. Traceable."""
    return eqx.tree_at(lambda p: p.key, resolution.apply(program, list(values)), jnp.asarray(key))


@eqx.filter_jit
def _keys(seed, indices):
    return jax.lax.map(lambda i: sample_key(seed, i), indices)


def draw_keys(seed, indices) -> jax.Array:
    """The trajectory keys of samples ``indices`` (int array): ``(n, 2)`` uint32, one :func:`sample_key` each."""
    return _keys(jnp.asarray(seed, dtype=jnp.int64), jnp.asarray(indices, dtype=jnp.int64))


def sample_values(dset: DispersionSet, seed, index) -> tuple:
    """The dispersed values (deck units, one array per path) of sample ``index`` of the study with root ``seed``:
    ``fold_in(PRNGKey(seed), index)``, then ``fold_in(., path_hash)`` per dispersion. Traceable."""
    key = jax.random.fold_in(jax.random.PRNGKey(seed), index)
    out = []
    for d, (a, b), h, extra in zip(dset.dispersions, dset.slices, dset.keys, dset.extra):
        k = jax.random.fold_in(key, jnp.uint32(h))
        out += d.values(k, tuple(jnp.asarray(v) for v in dset.nominal[a:b]), extra)
    return tuple(out)


@eqx.filter_jit
def _draw(dset, seed, indices):
    return jax.lax.map(lambda i: sample_values(dset, seed, i), indices)


def draw(dset: DispersionSet, seed, indices) -> tuple:
    """The dispersed values of samples ``indices`` (int array): one array per path, leading axis the samples.
    Jitted (seed and indices are traced: no recompile per seed). Samples are drawn one at a time (``lax.map``, not
    ``vmap``): XLA's batched matrix product gives last-bit differences between batch sizes (measured: the
    Gauss-Markov profile ``L z`` for a batch of 4 against 12), so a sample's values are the same alone or in any
    batch only when each is drawn by the same unbatched code."""
    return _draw(dset, jnp.asarray(seed, dtype=jnp.int64), jnp.asarray(indices, dtype=jnp.int64))
