"""The deck-path resolver (DESIGN 7 "Addressing"): a path names a deck input; :func:`resolve` finds every
Program leaf it feeds, and ``Resolution.apply`` sets them so that the Program equals what input processing
builds from the deck with the new values — checked here against ``build_mission`` of the edited deck."""

import re
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax._checks import InputError
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.studies.dispersions import check as check_dispersions
from flightsim_jax.studies import paths as paths_module
from flightsim_jax.studies.paths import deck_value, resolve, resolve_accepted, with_deck_value

PATHS = (
    "events.E1.propulsion.thrust_vac",  # first event: models and table row 0
    "events.E4.propulsion.isp_vac",  # a later event's row
    "events.E1.guidance.pitch_deg",  # degrees
    "events.E1.mass.dry_masses[2]",  # one element; also the liftoff mass in y0.m
    "events.E7.criteria[0].target",
    "events[2].guidance.target_radius",  # event by index (E3)
    "tables.cd_launch.values",  # a whole array, through a named table
    "initial.latitude_deg",  # the initial state and the launch-frame attitude references
    "initial.euler_deg[1]",
)


@pytest.fixture(scope="module")
def deck():
    spec = load_deck(resources.files("flightsim_jax") / "missions/four_stage.toml")
    return spec, build_mission(spec), resolve(spec, PATHS)


def _perturbed(resolution, seed, size=0.01):
    rng = np.random.default_rng(seed)
    return [v * (1 + size * rng.standard_normal(v.shape)) for v in resolution.nominal_values()]


def _worst_gap(p, q):
    """Largest leaf difference relative to the leaf's magnitude; non-float leaves must be equal."""
    worst = 0.0
    for a, b in zip(jax.tree.leaves(p), jax.tree.leaves(q)):
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape
        if a.dtype.kind != "f":
            assert np.array_equal(a, b)
        elif a.size:
            worst = max(worst, float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300)))
    return worst


def test_nominal_values_leave_the_program_bit_for_bit(deck):
    spec, program, res = deck
    assert [float(np.sum(v)) for v in res.nominal_values()] == [float(np.sum(deck_value(spec, p))) for p in PATHS]
    same = res.apply(program, res.nominal_values())
    assert all(bool(jnp.all(a == b)) for a, b in zip(jax.tree.leaves(program), jax.tree.leaves(same)))


def test_every_leaf_a_path_feeds_is_found(deck):
    _, _, res = deck
    fed = dict(zip(res.paths, res.fed))
    assert fed["events.E1.propulsion.thrust_vac"] == (".models.propulsion.candidates[0].thrust_vac",
                                                      ".table.propulsion.candidates[0].thrust_vac")
    assert fed["events.E4.propulsion.isp_vac"] == (".table.propulsion.candidates[0].isp_vac",)
    assert ".y0.m" in fed["events.E1.mass.dry_masses[2]"]
    assert fed["events.E7.criteria[0].target"] == (".criterion_target",)
    assert any("q_eci_ref" in k for k in fed["initial.latitude_deg"])
    assert fed["initial.euler_deg[1]"] == (".y0",)


@pytest.mark.parametrize("seed", [0, 1])
def test_apply_equals_input_processing_of_the_edited_deck(deck, seed):
    spec, program, res = deck
    values = _perturbed(res, seed)
    edited = spec
    for path, value in zip(PATHS, values):
        edited = with_deck_value(edited, path, value)
    expected = build_mission(edited)
    # measured 1.4e-14 (y0.w: the Earth-rate part of the body rates, re-derived as nominal + difference)
    assert _worst_gap(expected, jax.jit(res.apply)(program, values)) < 4e-14


def test_apply_under_vmap_equals_a_loop(deck):
    _, program, res = deck
    batch = [_perturbed(res, s) for s in (2, 3, 4)]
    stacked = [jnp.stack([b[i] for b in batch]) for i in range(len(PATHS))]
    apply = jax.jit(lambda p, v: res.apply(p, v))  # compiled (op by op it takes ~10x longer)
    batched = jax.jit(jax.vmap(res.apply, in_axes=(None, 0)))(program, stacked)
    for j, values in enumerate(batch):
        one = apply(program, values)
        assert _worst_gap(one, jax.tree.map(lambda x: x[j], batched)) < 4e-16


def test_apply_differentiates(deck):
    _, program, res = deck
    values = res.nominal_values()

    def pitch_and_mass(v):
        p = res.apply(program, list(v))
        return p.models.guidance.candidates[0].pitch, p.y0.m

    jac = jax.jit(jax.jacfwd(pitch_and_mass))(tuple(jnp.asarray(v) for v in values))  # compiled: 0.7 s, not 13 s
    i_pitch, i_dry = PATHS.index("events.E1.guidance.pitch_deg"), PATHS.index("events.E1.mass.dry_masses[2]")
    assert jac[0][i_pitch] == pytest.approx(np.pi / 180, rel=1e-14)
    assert jac[1][i_dry] == pytest.approx(1.0, rel=1e-14)  # liftoff mass = sum of the stack
    assert jac[0][i_dry] == 0.0


def _element_by_element(spec, paths, monkeypatch):
    """:func:`resolve` with every element nudged alone (the route it takes when the combined builds cannot decide)."""
    with monkeypatch.context() as m:
        m.setattr(paths_module, "_probe_together", lambda *args: None)
        return resolve(spec, paths)


def _entries(res):
    """``{(leaf, position, path, element): coefficient}`` of a resolution's linear map."""
    return {(leaf, q, i, e): c for leaf, pos, i, elem, coef in res.linear for q, e, c in zip(pos, elem, coef)}


BUNDLED_DISPERSED = tuple(p for d in check_dispersions(load_deck(resources.files("flightsim_jax")
                                                                  / "missions/four_stage.toml"))[0] for p in d.paths)


@pytest.mark.parametrize("paths", [PATHS, BUNDLED_DISPERSED], ids=["paths", "bundled_dispersions"])
def test_resolving_together_equals_element_by_element(deck, paths, monkeypatch):
    """The three combined builds find the leaves, coefficients (the same bits: each leaf element fed by one input
    element moves by the same nudge as alone) and fed leaves, the initial state's included, that one build per
    element finds, without falling back to it. Seen to fail: with the element a ratio names off by one, no ratio
    matches and the resolver falls back to one build per element."""
    spec, _, _ = deck
    calls = []
    original = paths_module._probe_linear
    with monkeypatch.context() as m:
        m.setattr(paths_module, "_probe_linear", lambda *a: calls.append(a[1]) or original(*a))
        together = resolve(spec, paths)
    assert calls == []  # decided by the combined builds
    alone = _element_by_element(spec, paths, monkeypatch)
    assert _entries(together) == _entries(alone) and together.fed == alone.fed
    assert together.feeds_initial_state and together.launch_positions == alone.launch_positions


def test_undecided_together_is_resolved_element_by_element(monkeypatch):
    """Where the combined builds cannot decide (here: input processing refuses the combined nudge, as it would a
    set of breakpoints the different multiples put out of order), each element is nudged alone, with the same
    result."""
    spec = load_deck(resources.files("flightsim_jax") / "missions/four_stage.toml")
    paths = ("tables.cd_launch.breakpoints", "events.E1.mass.dry_masses[2]")
    together = resolve(spec, paths)
    calls = []
    original = paths_module._probe_linear
    monkeypatch.setattr(paths_module, "_probe_linear", lambda *a: calls.append(a[1]) or original(*a))
    monkeypatch.setattr(paths_module, "_build_like", lambda *a: None)  # every combined build refused
    alone = resolve(spec, paths)
    assert calls == list(paths)
    assert _entries(together) == _entries(alone) and together.fed == alone.fed


@pytest.mark.parametrize("paths", [("tables.cd_launch.values", "tables.cd_launch.values[2]"),
                                   ("events.E4.propulsion.thrust_vac", "events[3].propulsion.thrust_vac")])
def test_paths_naming_one_input_twice_are_refused(deck, paths):
    spec, _, _ = deck
    with pytest.raises(InputError, match=rf"^{re.escape(paths[1])}: names an input that {re.escape(paths[0])} names"):
        resolve(spec, paths)


def test_resolve_accepted_sorts_out_the_refused_paths():
    """The sensitivities' route: every numeric input at once, the refused ones (stage indices: integers) found by
    halving, each with the message of resolving it alone; the accepted ones resolved as one."""
    from flightsim_jax.studies.sensitivity import numeric_paths

    spec = load_deck(resources.files("flightsim_jax") / "missions/four_stage.toml")
    paths = numeric_paths(spec)
    res, skipped = resolve_accepted(spec, paths)
    refused = [p for p, _ in skipped]
    assert sorted(refused) == sorted(p for p in paths if p.endswith(".stage"))
    assert res.paths == tuple(p for p in paths if p not in refused)
    for path, message in skipped:
        with pytest.raises(InputError) as err:
            resolve(spec, [path])
        assert message == str(err.value) and "expected an integer" in message


@pytest.mark.parametrize("path, message", [
    ("events.E44.propulsion.thrust_vac", "no event 'E44'.*did you mean 'E4'"),
    ("event.E4.propulsion.thrust_vac", "unknown root 'event'.*did you mean 'events'"),
    ("solver.rtol", "static"),
    ("output.dt", "static"),
    ("initial.t0", "not given in \\[initial\\]"),
    ("initial.lattitude_deg", "not given in \\[initial\\].*did you mean 'latitude_deg'"),
    ("events.E4.propulsion.thrust", "not given at events\\[3\\] \\(E4\\).propulsion.*did you mean 'thrust_vac'"),
    ("events.E4.propulsion.model", "model selection is static"),
    ("events.E1.aerodynamics.cd", "vary tables.cd_launch.values"),
    ("events.E1.guidance.q_eci_ref", "is 'launch'"),
    ("events.E1.mass.stage", "refuses every nearby value.*expected an integer"),
    ("events.E7.criteria[0].quantity", "static"),
    ("events.E7.criteria[3].target", "has 2 criteria"),
    ("events.E1.mass.dry_masses[9]", "index 9 out of range"),
    ("tables.cd_launch.value", "did you mean 'values'"),
    ("events.E2.class", "static"),
    ("events.E2.guidance.pitch", "not given"),
])
def test_bad_paths_are_refused_naming_the_path(deck, path, message):
    spec, _, _ = deck
    with pytest.raises(InputError, match=message) as err:
        resolve(spec, [path])
    assert str(err.value).startswith(path)


RADAR_DECK = Path(__file__).parent / "data" / "radar_pass.toml"
STATION_PATHS = ("tracking.stations.KWAJ.range_bias", "tracking.stations[1].latitude_deg",
                 "tracking.stations.KWAJ.elevation_sigma_deg")


@pytest.fixture(scope="module")
def radar_deck():
    spec = load_deck(RADAR_DECK)
    return spec, build_mission(spec), resolve(spec, STATION_PATHS)


def test_station_paths_feed_the_ground_radar(radar_deck):
    """A ground station's numbers are study inputs like any other (a tracking error analysis disperses the radars'
    biases and noise, or a site's survey): each path feeds its station's entry of the tracking model, in radians
    where the deck gives degrees, and apply equals input processing of the edited deck."""
    spec, program, res = radar_deck
    fed = dict(zip(res.paths, res.fed))
    assert fed["tracking.stations.KWAJ.range_bias"] == (".models.tracking.range_bias", ".table.tracking.range_bias")
    assert all(k.endswith("tracking.latitude") for k in fed["tracking.stations[1].latitude_deg"])
    values = [np.asarray(16.5), np.asarray(5.25), np.asarray(0.02)]
    edited = spec
    for path, value in zip(STATION_PATHS, values):
        edited = with_deck_value(edited, path, value)
    got = jax.jit(res.apply)(program, values)
    assert _worst_gap(build_mission(edited), got) < 6e-16  # measured 1.9e-16 (a latitude: deg2rad of the nominal, plus the difference)
    np.testing.assert_array_equal(np.asarray(got.models.tracking.range_bias), [16.5, 0.0])
    np.testing.assert_allclose(np.asarray(got.models.tracking.latitude), np.deg2rad([8.0, 5.25]), rtol=1e-15)


@pytest.mark.parametrize("path, message", [
    ("tracking.stations.KWAJX.range_bias", "no station 'KWAJX'.*did you mean 'KWAJ'"),
    ("tracking.stations[2].range_bias", "the deck has 2 stations"),
    ("tracking.stations.KWAJ.name", "static"),
    ("tracking.stations.KWAJ.period", "sample period is static"),
    ("tracking.stations.KWAJ.range_bais", "no key 'range_bais'.*did you mean 'range_bias'"),
    ("tracking.stations.GUAM.range_bias", "not given at tracking.stations\\[1\\] \\(GUAM\\)"),
    ("tracking.KWAJ.range_bias", "expected tracking.stations.NAME.KEY"),
])
def test_bad_station_paths_are_refused_naming_the_path(radar_deck, path, message):
    spec, _, _ = radar_deck
    with pytest.raises(InputError, match=message) as err:
        resolve(spec, [path])
    assert str(err.value).startswith(path)
