"""Dispersions of Monte Carlo studies (issue 8, ``flightsim_jax.studies.dispersions``): every distribution's
marginal against its CDF (Kolmogorov-Smirnov at 1 % on 1e5 draws), the correlation of the multivariate normal and
of the Gauss-Markov profile within their sampling error, reproducible sampling (a dispersion's draws do not depend
on the others, a sample is the same alone or in a batch) and the refusal of bad dispersions before any compile."""

import dataclasses

import jax
import numpy as np
import pytest
from scipy import stats

import flightsim_jax  # noqa: F401  (float64)
from flightsim_jax import InputError
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import parse_deck
from flightsim_jax.studies import dispersions as D
from flightsim_jax.studies.paths import deck_value

import tomllib

SMALL_DECK = """
[mission]
name = "two-stage sounding rocket"

[initial]
latitude_deg = 28.5
longitude_deg = -80.5
altitude_m = 0.0
velocity_ned = [0.0, 0.0, 0.0]
euler_deg = [0.0, 85.0, 90.0]

[solver]
rtol = 1e-8
atol = 1e-6
max_steps = 2048
t_max = 2000.0
min_altitude = -1000.0

[output]
dt = 10.0
quantities = ["altitude", "mass"]

[tables.cd_launch]
breakpoints = [0.0, 0.9, 1.2, 3.0, 10.0]
values = [0.30, 0.40, 0.60, 0.35, 0.25]

[tables.density_factor]
breakpoints = [0.0, 10.0e3, 20.0e3, 40.0e3, 80.0e3, 200.0e3]
values = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]

[[events]]
name = "E1"
[events.inputs.earth]
model = "wgs84"
[events.inputs.gravity]
model = "point_mass"
[events.inputs.atmosphere]
model = "us1976"
density_factor = "density_factor"
[events.inputs.aerodynamics]
model = "mach_table_drag"
cd = "cd_launch"
area = 1.0
[events.inputs.mass]
model = "staged"
dry_masses = [1000.0, 300.0]
propellant_masses = [6000.0, 1500.0]
payload_mass = 100.0
[events.inputs.propulsion]
model = "rocket"
thrust_vac = 200.0e3
isp_vac = 250.0
[events.inputs.guidance]
model = "constant_attitude"
pitch_deg = 85.0
yaw_deg = 90.0
[events.inputs.rotational]
model = "3dof"

[[events]]
name = "E2"
jettison = true
criteria = [{ quantity = "propellant", target = 0.0, direction = "falling", scale = 100.0 }]
[events.inputs.mass]
stage = 1
[events.inputs.propulsion]
thrust_vac = 40.0e3
isp_vac = 280.0

[[events]]
name = "E3"
criteria = [{ quantity = "propellant", target = 0.0, direction = "falling", scale = 100.0 }]
[events.inputs.propulsion]
model = "null"

[[events]]
name = "E4"
criteria = [{ quantity = "flight_path_angle", target = 0.0, direction = "falling", scale = 0.01 }]
"""

N = 100_000
ALPHA = 0.01  # significance of every distribution test

DIST = {  # one dispersion of each kind, drawn in value mode (the draw itself), on distinct deck inputs
    "normal": D.Normal("events.E1.propulsion.thrust_vac", mode="value", sigma=2.0, mean=1.0),
    "uniform": D.Uniform("events.E1.propulsion.isp_vac", mode="value", low=-0.5, high=1.5),
    "truncated": D.TruncatedNormal("events.E2.propulsion.isp_vac", mode="value", sigma=0.3, mean=0.1,
                                   lower_sigma=-1.0, upper_sigma=2.5),
    "lognormal": D.LogNormal("events.E2.propulsion.thrust_vac", mode="value", sigma=0.4, mu=0.2),
    "choice": D.Choice("events.E1.mass.payload_mass", mode="value", choices=(1.0, 2.0, 5.0), weights=(1.0, 2.0, 1.0)),
    "mvn": D.MultivariateNormal(("events.E1.aerodynamics.area", "events.E1.guidance.pitch_deg",
                                 "events.E1.guidance.yaw_deg"), sigmas=(1.0, 2.0, 0.5),
                                correlation=((1.0, 0.8, -0.3), (0.8, 1.0, 0.1), (-0.3, 0.1, 1.0)),
                                means=(0.0, 1.0, -1.0), mode="offset"),
    "profile": D.GaussMarkovProfile("tables.density_factor.values", mode="offset", sigma=0.1,
                                    correlation_length=15.0e3),
}


@pytest.fixture(scope="module")
def spec():
    return parse_deck(tomllib.loads(SMALL_DECK), "small")


@pytest.fixture(scope="module")
def program(spec):
    return build_mission(spec)


@pytest.fixture(scope="module")
def drawn(spec, program):
    dset = D.prepare(spec, list(DIST.values()), program)
    values = jax.device_get(D.draw(dset, 20261215, np.arange(N)))
    return dset, dict(zip(dset.paths, values))


def _ks(x, cdf):
    p = stats.kstest(x, cdf).pvalue
    print(f"KS p-value {p:.3g}")
    assert p > ALPHA


def test_normal(drawn):
    _ks(drawn[1]["events.E1.propulsion.thrust_vac"], stats.norm(1.0, 2.0).cdf)


def test_uniform(drawn):
    _ks(drawn[1]["events.E1.propulsion.isp_vac"], stats.uniform(-0.5, 2.0).cdf)


def test_truncated_normal(drawn):
    x = drawn[1]["events.E2.propulsion.isp_vac"]
    _ks(x, stats.truncnorm(-1.0, 2.5, loc=0.1, scale=0.3).cdf)
    assert x.min() > 0.1 - 0.3 and x.max() < 0.1 + 0.75  # inside the bounds, none piled on them
    assert np.sum(x == x.max()) == 1 and np.sum(x == x.min()) == 1


def test_lognormal(drawn):
    _ks(drawn[1]["events.E2.propulsion.thrust_vac"], stats.lognorm(0.4, scale=np.exp(0.2)).cdf)


def test_choice(drawn):
    x = drawn[1]["events.E1.mass.payload_mass"]
    counts = np.array([np.sum(x == c) for c in (1.0, 2.0, 5.0)])
    assert counts.sum() == N  # nothing but the choices
    p = stats.chisquare(counts, N * np.array([0.25, 0.5, 0.25])).pvalue
    print(f"chi-square p-value {p:.3g}")
    assert p > ALPHA


def _fisher_z_ok(r_hat, r, n, k_sigma=3.29):
    """Sample correlation ``r_hat`` of ``n`` pairs consistent with ``r`` (Fisher z, two-sided 0.1 % per entry)."""
    z = (np.arctanh(r_hat) - np.arctanh(r)) * np.sqrt(n - 3)
    print(f"r = {r:+.4f}, sample {r_hat:+.4f}, z = {z:+.2f}")
    return abs(z) < k_sigma


def test_multivariate_normal(spec, drawn):
    dset, v = drawn
    d = DIST["mvn"]
    nominal = [D.deck_value(spec, p) for p in d.paths]
    x = np.stack([v[p] - v0 for p, v0 in zip(d.paths, nominal)], axis=1)  # offset mode: the draws
    for j in range(3):
        _ks(x[:, j], stats.norm(d.means[j], d.sigmas[j]).cdf)
    r_hat = np.corrcoef(x.T)
    for i in range(3):
        for j in range(i + 1, 3):
            assert _fisher_z_ok(r_hat[i, j], d.correlation[i][j], N)


def test_gauss_markov_profile(spec, drawn):
    h = D.deck_value(spec, "tables.density_factor.breakpoints")
    x = drawn[1]["tables.density_factor.values"] - D.deck_value(spec, "tables.density_factor.values")
    d = DIST["profile"]
    for j in range(h.size):
        _ks(x[:, j], stats.norm(0.0, d.sigma).cdf)
    r_hat = np.corrcoef(x.T)
    for i in range(h.size):
        for j in range(i + 1, h.size):
            assert _fisher_z_ok(r_hat[i, j], np.exp(-abs(h[i] - h[j]) / d.correlation_length), N)


WIND_TABLE = """
[tables.wind]
breakpoints = [0.0, 2000.0, 5000.0, 12000.0]
values = [[1.0, 3.0, 0.0], [2.0, 8.0, 0.0], [3.0, 15.0, 0.0], [0.0, 30.0, 0.0]]
"""


def test_gauss_markov_profile_of_a_vector_table():
    """A profile over a table of vectors (a wind profile, NED components): each component its own profile (marginals
    N(0, sigma), the breakpoints correlated by exp(-|dh| / L)), the components independent of one another, and
    LinCov's moments of the values (flattened row by row) kron(C, I_3)."""
    deck = SMALL_DECK.replace("[[events]]", WIND_TABLE + "\n[[events]]", 1).replace(
        '[events.inputs.rotational]', '[events.inputs.wind]\nmodel = "tabulated"\nprofile = "wind"\n'
                                      '[events.inputs.rotational]', 1)
    spec = parse_deck(tomllib.loads(deck), "wind")
    profile = D.GaussMarkovProfile("tables.wind.values", mode="offset", sigma=4.0, correlation_length=3000.0)
    dset = D.prepare(spec, [profile], build_mission(spec))
    (values,) = jax.device_get(D.draw(dset, 11, np.arange(N)))
    nominal = D.deck_value(spec, "tables.wind.values")
    x = (np.asarray(values) - nominal).reshape(N, -1)  # columns (breakpoint, component), row by row
    h = D.deck_value(spec, "tables.wind.breakpoints")
    for j in range(x.shape[1]):
        _ks(x[:, j], stats.norm(0.0, profile.sigma).cdf)
    c = np.exp(-np.abs(h[:, None] - h[None, :]) / profile.correlation_length)
    expected = np.kron(c, np.eye(3))
    r_hat = np.corrcoef(x.T)
    for a in range(x.shape[1]):
        for b in range(a + 1, x.shape[1]):
            assert _fisher_z_ok(r_hat[a, b], expected[a, b], N)
    mean, cov = profile.value_moments(np.reshape(nominal, -1), dset.extra[0])
    np.testing.assert_array_equal(mean, np.reshape(nominal, -1))
    np.testing.assert_allclose(cov, profile.sigma**2 * expected, rtol=1e-12, atol=1e-12)


def test_scale_offset_and_shared(spec, program):
    """Scale mode multiplies by 1 + x (the log-normal by its factor), offset adds x; shared: one draw for all."""
    base = [D.Normal("events.E1.propulsion.thrust_vac", sigma=0.01),
            D.LogNormal("events.E1.propulsion.isp_vac", sigma=0.01),
            D.Normal("tables.cd_launch.values", sigma=0.05, shared=True),
            D.Uniform("events.E1.mass.dry_masses", low=-10.0, high=10.0, mode="offset")]
    dset = D.prepare(spec, base, program)
    v = jax.device_get(D.draw(dset, 3, np.arange(64)))
    raw = jax.device_get(D.draw(D.prepare(spec, [dataclasses.replace(d, mode="value") for d in base], program),
                                3, np.arange(64)))
    nominal = dset.nominal
    np.testing.assert_array_equal(v[0], nominal[0] * (1.0 + raw[0]))
    np.testing.assert_array_equal(v[1], nominal[1] * raw[1])
    np.testing.assert_array_equal(v[2], nominal[2] * (1.0 + raw[2]))
    assert np.all(raw[2] == raw[2][:, :1])  # one draw shared by the table's elements
    np.testing.assert_array_equal(v[3], nominal[3] + raw[3])
    assert np.all(raw[3][:, 0] != raw[3][:, 1])  # independent per element


def test_adding_a_dispersion_changes_no_other_draw(spec, program):
    a = [DIST["normal"], DIST["mvn"], DIST["profile"]]
    b = [DIST["uniform"], DIST["normal"], DIST["choice"], DIST["profile"], DIST["mvn"]]  # inserted, reordered
    va = dict(zip(*(lambda s: (s.paths, D.draw(s, 11, np.arange(50))))(D.prepare(spec, a, program))))
    vb = dict(zip(*(lambda s: (s.paths, D.draw(s, 11, np.arange(50))))(D.prepare(spec, b, program))))
    for path, value in va.items():
        np.testing.assert_array_equal(np.asarray(value), np.asarray(vb[path]), err_msg=path)
    # and another seed or sample index does change them
    assert not np.array_equal(np.asarray(va[DIST["normal"].path])[1:], np.asarray(va[DIST["normal"].path])[:-1])


def test_a_draw_is_the_documented_recipe(spec, program):
    """The README's and the module's recipe, written out here apart from the library: sample ``i`` keys
    ``fold_in(PRNGKey(seed), i)``, each dispersion ``fold_in(that, h)`` with ``h`` the first 4 bytes (little-endian)
    of SHA-256 of its path, and the draw is the distribution's JAX sampler on that key, combined with the deck's
    nominal by the mode. ``draw`` gives exactly these values."""
    import hashlib

    normal = D.Normal("events.E1.propulsion.thrust_vac", mode="scale", sigma=0.01, mean=0.002)
    uniform = D.Uniform("events.E1.propulsion.isp_vac", mode="offset", low=-2.0, high=3.0)
    dset = D.prepare(spec, [normal, uniform], program)
    seed, samples = 20261222, np.array([0, 7, 123456])
    drawn = jax.device_get(D.draw(dset, seed, samples))
    for d, got in zip((normal, uniform), drawn):
        v0 = deck_value(spec, d.path)
        h = int.from_bytes(hashlib.sha256(d.path.encode()).digest()[:4], "little")
        for row, i in zip(got, samples):
            key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), int(i)), np.uint32(h))
            if d is normal:
                want = v0 * (1.0 + (0.002 + 0.01 * jax.random.normal(key, np.shape(v0), dtype=float)))
            else:
                want = v0 + jax.random.uniform(key, np.shape(v0), dtype=float, minval=-2.0, maxval=3.0)
            np.testing.assert_array_equal(row, np.asarray(want), err_msg=f"{d.path}, sample {i}")


def test_a_sample_alone_equals_its_row_in_a_batch(drawn):
    dset, _ = drawn
    batch = jax.device_get(D.draw(dset, 5, np.arange(100, 164)))
    for i in (100, 137, 163):
        alone = jax.device_get(D.draw(dset, 5, np.array([i])))
        for b, a in zip(batch, alone):
            np.testing.assert_array_equal(a[0], b[i - 100])


# --- bad input: refused before any compile, the deck field named ------------------------------------------


DISPERSIONS_DECK = """
[[dispersions]]
path = "events.E1.propulsion.thrust_vac"
distribution = "normal"
three_sigma = 0.02

[[dispersions]]
path = "tables.cd_launch.values"
distribution = "normal"
three_sigma = 0.10
shared = true

[[dispersions]]
paths = ["events.E1.guidance.pitch_deg", "events.E1.guidance.yaw_deg"]
distribution = "multivariate_normal"
mode = "offset"
sigmas = [0.1, 0.2]
correlation = [[1.0, 0.5], [0.5, 1.0]]
"""


def _deck(extra):
    return tomllib.loads(SMALL_DECK + extra)


def test_deck_section_parses_and_run_ignores_it(spec, program):
    with_disp = parse_deck(_deck(DISPERSIONS_DECK), "small")
    parsed, _ = D.check(with_disp)  # the studies parse the deck's section (input processing keeps it as given)
    assert [type(d).__name__ for d in parsed] == ["Normal", "Normal", "MultivariateNormal"]
    assert parsed[0].sigma == pytest.approx(0.02 / 3, rel=1e-15)
    assert parsed[1].shared
    other = build_mission(with_disp)
    assert jax.tree.structure(other) == jax.tree.structure(program)
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(other), jax.tree.leaves(program)))
    dset = D.prepare(with_disp)
    assert dset.paths == ("events.E1.propulsion.thrust_vac", "tables.cd_launch.values",
                          "events.E1.guidance.pitch_deg", "events.E1.guidance.yaw_deg")


@pytest.fixture
def no_compile(monkeypatch):
    """Any solve or compile of a mission during the checks is a failure."""
    import diffrax

    from flightsim_jax.executive import trajectory

    def refuse(*a, **k):
        raise AssertionError("compiled before the input was checked")

    monkeypatch.setattr(diffrax, "diffeqsolve", refuse)
    monkeypatch.setattr(trajectory, "_run", refuse)


DECK_ERRORS = [  # (deck text, the field the message must name, a phrase of the problem)
    ('[[dispersions]]\npath = "events.E1.propulsion.thrust_vac"\ndistribution = "gaussian"\nsigma = 1.0\n',
     "dispersions[0].distribution", "unknown distribution 'gaussian'"),
    ('[[dispersions]]\npath = "events.E1.propulsion.thrust_vac"\ndistribution = "normal"\nsigma = -1.0\n',
     "dispersions[0].sigma", "> 0"),
    ('[[dispersions]]\npath = "events.E1.propulsion.thrust_vac"\ndistribution = "normal"\nsigma = 1.0\n'
     'mode = "relative"\n',
     "dispersions[0].mode", "unknown mode"),
    ('[[dispersions]]\npath = "events.E1.propulsion.thrust_vac"\ndistribution = "uniform"\nlow = 2.0\nhigh = 1.0\n',
     "dispersions[0].high", "high > low"),
    ('[[dispersions]]\npath = "events.E1.propulsion.thrust_vac"\ndistribution = "truncated_normal"\nsigma = 1.0\n'
     'lower_sigma = 2.0\nupper_sigma = -2.0\n', "dispersions[0].upper_sigma", "upper_sigma > lower_sigma"),
    ('[[dispersions]]\npaths = ["events.E1.guidance.pitch_deg", "events.E1.guidance.yaw_deg"]\n'
     'distribution = "multivariate_normal"\nsigmas = [1.0, 1.0]\ncorrelation = [[1.0, 1.2], [1.2, 1.0]]\n',
     "dispersions[0].correlation", "[-1, 1]"),
    ('[[dispersions]]\npaths = ["events.E1.guidance.pitch_deg", "events.E1.guidance.yaw_deg", '
     '"events.E1.aerodynamics.area"]\n'
     'distribution = "multivariate_normal"\nsigmas = [1.0, 1.0, 1.0]\n'
     'correlation = [[1.0, 0.9, 0.9], [0.9, 1.0, -0.9], [0.9, -0.9, 1.0]]\n',
     "dispersions[0].correlation", "not positive definite"),
    ('[[dispersions]]\npath = "events.E1.propulsion.thrust_vac"\ndistribution = "normal"\nsigma = 1.0\nsgima = 2\n',
     "dispersions[0].sgima", "did you mean 'sigma'"),
]


@pytest.mark.parametrize("text, field, phrase", DECK_ERRORS)
def test_bad_dispersion_table_refused_naming_its_key(text, field, phrase, no_compile):
    spec = parse_deck(_deck(text), "small")  # flightsim run's path: the section is kept as given, not read
    with pytest.raises(InputError) as err:
        D.check(spec)
    print(err.value)
    assert err.value.field == field and phrase in str(err.value)


PATH_ERRORS = [  # (dispersion, a phrase the message must hold besides the path)
    (D.Normal("events.E9.propulsion.thrust_vac", sigma=1.0), "no event 'E9'"),
    (D.Normal("events.E2.propulsion.exit_area", sigma=1.0), "not given at events[1] (E2).propulsion"),
    (D.Normal("events.E1.aerodynamics.cd", sigma=1.0), "vary tables.cd_launch.values"),
    (D.Normal("solver.rtol", sigma=1.0), "static"),
    (D.Normal("events.E2.mass.stage", sigma=1.0), "integer"),
    (D.Normal("tables.nope.values", sigma=1.0), "no table 'nope'"),
]


@pytest.mark.parametrize("dispersion, phrase", PATH_ERRORS)
def test_bad_path_refused_before_compile(spec, dispersion, phrase, no_compile):
    with pytest.raises(InputError) as err:
        D.prepare(spec, [DIST["normal"], dispersion])
    print(err.value)
    assert str(err.value).startswith("dispersions[1].path:") and dispersion.path in str(err.value)
    assert phrase in str(err.value)


def test_dispersed_twice_and_shape_refused(spec, no_compile):
    with pytest.raises(InputError, match=r"dispersions\[1\]\.path: 'events.E1.propulsion.thrust_vac' is already"):
        D.prepare(spec, [DIST["normal"], D.Uniform("events.E1.propulsion.thrust_vac")])
    with pytest.raises(InputError, match=r"dispersions\[0\]\.sigmas: expected 3 sigmas"):
        D.prepare(spec, [D.MultivariateNormal(("events.E1.mass.dry_masses", "events.E1.aerodynamics.area"),
                                              sigmas=(1.0, 1.0), correlation=((1.0, 0.0), (0.0, 1.0)))])
    with pytest.raises(InputError, match=r"dispersions\[0\]\.path: a gauss_markov profile"):
        D.prepare(spec, [D.GaussMarkovProfile("events.E1.mass.dry_masses", sigma=0.1, correlation_length=1.0)])


def test_bundled_deck_dispersions_are_issue_7s_population():
    """The bundled deck's [[dispersions]] disperse what ``analysis.disperse_population`` does, by the same
    3-sigma amounts: for any factors, the deck values they give produce the Program disperse_population gives."""
    from importlib import resources

    from flightsim_jax.analysis import POPULATION_3SIGMA, PopulationFactors, disperse_population
    from flightsim_jax.mission.deck import load_deck

    spec = load_deck(resources.files("flightsim_jax").joinpath("missions/four_stage.toml"))
    program = build_mission(spec)  # flightsim run's path: the dispersions are ignored
    dset = D.prepare(spec, program=program)
    parsed, _ = D.check(spec)
    sigma = {d.path: d.sigma for d in parsed}
    stage_events = ("E1", "E3", "E4", "E6")
    for s, e in enumerate(stage_events):
        assert sigma[f"events.{e}.propulsion.thrust_vac"] == pytest.approx(POPULATION_3SIGMA["thrust"] / 3, rel=1e-15)
        assert sigma[f"events.{e}.propulsion.isp_vac"] == pytest.approx(POPULATION_3SIGMA["isp"] / 3, rel=1e-15)
    for path, key in (("events.E1.mass.dry_masses", "dry_mass"), ("events.E1.mass.propellant_masses", "propellant"),
                      ("tables.cd_launch.values", "cd"), ("events.E1.atmosphere.density_scale", "density")):
        assert sigma[path] == pytest.approx(POPULATION_3SIGMA[key] / 3, rel=1e-15)
    assert all(d.mode == "scale" and isinstance(d, D.Normal) for d in parsed)
    assert [d.path for d in parsed if d.shared] == ["tables.cd_launch.values"]
    rng = np.random.default_rng(0)
    f = PopulationFactors(thrust=1 + 0.02 * rng.normal(size=4), isp=1 + 0.01 * rng.normal(size=4),
                          dry_mass=1 + 0.01 * rng.normal(size=4), propellant=1 + 0.005 * rng.normal(size=4),
                          cd=np.asarray(1.05), density=np.asarray(0.93))
    factor = {f"events.{e}.propulsion.thrust_vac": f.thrust[s] for s, e in enumerate(stage_events)}
    factor |= {f"events.{e}.propulsion.isp_vac": f.isp[s] for s, e in enumerate(stage_events)}
    factor |= {"events.E1.mass.dry_masses": f.dry_mass, "events.E1.mass.propellant_masses": f.propellant,
               "tables.cd_launch.values": f.cd, "events.E1.atmosphere.density_scale": f.density}
    values = [v0 * factor[p] for p, v0 in zip(dset.paths, dset.nominal)]
    ours, theirs = dset.resolution.apply(program, values), disperse_population(program, f)

    def gap(a, b, where=True):
        a, b = np.asarray(a, float), np.asarray(b, float)
        where = np.reshape(where, np.shape(where) + (1,) * (a.ndim - np.ndim(where)))  # a row's flag per element
        return float(np.max(np.where(where, np.abs(a - b) / np.maximum(np.abs(b), 1e-300), 0.0), initial=0.0))

    # the data region where an event sets a value (rows it does not set are never read: the stage-3 engine's
    # row at E5, where the propulsion slot is null, is scaled by stage 4's factor there and by stage 3's here)
    table = max(gap(a, b, m) for a, b, m in zip(jax.tree.leaves(ours.table), jax.tree.leaves(theirs.table),
                                                jax.tree.leaves(program.mask)))
    rest = max(gap(a, b) for a, b in zip(jax.tree.leaves((ours.models, ours.y0)),
                                         jax.tree.leaves((theirs.models, theirs.y0))))
    print(f"deck dispersions vs disperse_population: data region {table:.2e}, models and y0 {rest:.2e} relative")
    assert table == 0.0 and rest < 6e-16  # y0.m: the liftoff mass summed in another order (measured 1.9e-16)
