"""Targeting (issue 9): the differential corrector of ``flightsim_jax.studies.targeting`` and its command line.

Compiled programs, shared through module-scoped fixtures:

- a two-body Hohmann transfer (a deck of its own, impulsive burns): the forward-mode Jacobian (two varies, two
  achieves) and the reverse-mode one (a third vary that moves nothing, for the zero-column refusal and the
  forward/reverse comparison);
- the same deck's targeting vmapped over six dispersed samples (batched targeting: one compile of the vmapped
  jacfwd, ~180 s cold at load 6.5), and the vmapped jacrev of batched reverse-mode targeting over two of them
  (compared with it: ~105 CPU s cold, ~55 s with the persistent cache);
- the bundled four-stage mission: the reverse-mode Jacobian of its ``[targeting]`` section (six varies, four
  achieves), compiled once by ``flightsim target`` and reused by the test that calls it again; and one forward
  run (``flightsim run`` of the written deck).
"""

import functools
import json
import math
import os
import tomllib
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax import InputError, cli
from flightsim_jax.mission.deck import load_deck, parse_deck
from flightsim_jax.executive.quantities import STATE_QUANTITIES
from flightsim_jax.studies import dispersions as disp
from flightsim_jax.studies import batched_targeting as bt
from flightsim_jax.studies import targeting as tg
from flightsim_jax.studies import vary_achieve as va

MU = 3.986004418e14  # [m^3/s^2]
R1, R2 = 7.0e6, 4.2e7  # circular orbit radii [m]
DV1 = math.sqrt(MU / R1) * (math.sqrt(2 * R2 / (R1 + R2)) - 1)  # Hohmann burns, vis-viva [m/s]
DV2 = math.sqrt(MU / R2) * (1 - math.sqrt(2 * R1 / (R1 + R2)))
BUNDLED = resources.files("flightsim_jax").joinpath("missions/four_stage.toml")

HOHMANN = (Path(__file__).resolve().parents[1] / "notebooks" / "hohmann_targeting.toml").read_text()  # also the notebook's
"""Circle R1 -> circle R2 with two impulsive burns along the velocity (VNB frame): the first 10 s after the
start, the second at the transfer's apoapsis (the inertial flight-path angle falling through zero, after it has
climbed through 0.01 rad). Achieved: the transfer's apoapsis radius at t⁻ of the second burn and the final
semi-major axis, both R2 (to 1 mm), which the vis-viva Hohmann burns DV1, DV2 give exactly."""


@pytest.fixture(scope="module")
def hohmann_spec():
    return parse_deck(tomllib.loads(HOHMANN))


@pytest.fixture(scope="module")
def hohmann(hohmann_spec):
    prep = tg.prepare(hohmann_spec, tg.problem_from_deck(hohmann_spec.targeting))
    return prep, tg.solve(prep)


def test_hohmann_burns_match_vis_viva(hohmann, hohmann_spec):
    """Targeted from (2000, 1000) m/s: converged within 10 iterations, and the burns on vis-viva's within
    :func:`_reference_bound`. Measured: 5 iterations (7 evaluations); burn errors -1.9e-13 and 1.3e-11 relative (the
    second burn is set by the final semi-major axis, whose sensitivity to it is 8x smaller than the transfer
    apoapsis' to the first), at 1/42 and 1/5.8 of the bound; the flight's global error 0.37 and 0.62 tolerances."""
    prep, res = hohmann
    assert prep.mode == "forward"  # two varies, two achieves
    assert res.converged, res.message
    assert len(res.iterations) - 1 <= 10
    np.testing.assert_array_less(np.abs(res.residual), 1.0)
    rel = res.values / np.array([DV1, DV2]) - 1
    bound, flight_error = _reference_bound(hohmann_spec, prep.problem, res.values, res.residual, [DV1, DV2])
    print(f"Hohmann: {len(res.iterations) - 1} iterations, {res.evaluations} evaluations; burns vs vis-viva {rel}; "
          f"bound {bound} (the flight's global error, estimated, in tolerances: {flight_error})")
    assert np.all(np.abs(rel) <= bound), (rel, bound)


FLIGHT_ERROR_MARGIN = 3.0
"""On the flight's global error in :func:`_reference_bound`, estimated from flights at a tenth of the deck's
tolerances: it moves with the burns (the step sequence does), so the margin covers the burns between the two points
it is estimated at, and a tighter flight's error that is not quite a tenth of the deck's."""


def _reference_bound(spec, problem, values, residual, reference):
    """Relative bound on targeted burns ``values`` [m/s] (leaving ``residual``, in tolerances, in the flight the
    targeter flew) against the analytic ``reference`` burns of ``spec``'s mission, and the flight's estimated global
    error (in tolerances).

    Error model: the reference burns zero the residual of the exact two-body flight; the targeter's flight has
    ``residual = r_exact(x) + e(x)``, so to first order ``x - x_ref = J^-1 (residual - e(x))``. The global error
    ``e`` is estimated at the targeted and at the reference burns as the difference from the same mission flown at a
    tenth of the deck's rtol and atol, divided by 0.9 (the tighter flight's own error taken as a tenth), and bounded
    by :data:`FLIGHT_ERROR_MARGIN` times the larger. Bound: ``|J^-1| (|residual| + FLIGHT_ERROR_MARGIN e)`` scaled
    back to m/s over the burns; the second-order term, ~|dx|^2 |J''|, is below 1e-20 here. Each estimate is a
    difference of two flights at the same burns, which a wrong reference moves alike, so a wrong reference fails.
    Seen to fail: with the first burn's vis-viva value 1 mm/s off, the error (4.3e-7 relative) exceeds the bound
    (1.8e-12) by 2e5."""
    import dataclasses

    import diffrax

    prep = tg.prepare(spec, problem)
    tight = tg.prepare(dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, rtol=0.1 * spec.solver.rtol,
                                                                            atol=0.1 * spec.solver.atol)), problem)
    start, scale = np.asarray(prep.compiled.start), np.asarray(prep.compiled.scale)
    adjoint = diffrax.RecursiveCheckpointAdjoint()

    def flown(p, x):
        return np.asarray(tg._residual(jnp.asarray(x), p.program, p.compiled, adjoint, None)[0])

    x, x_ref = ((np.asarray(v) - start) / scale for v in (values, reference))
    error = np.maximum(np.abs(flown(prep, x_ref) - flown(tight, x_ref)), np.abs(flown(prep, x) - flown(tight, x))) / 0.9
    _, jac, _ = tg.value_and_jacobian(prep, x)
    step = np.abs(np.linalg.inv(jac)) @ (np.abs(residual) + FLIGHT_ERROR_MARGIN * error)
    return step * scale / np.abs(np.asarray(reference)), error


def test_levenberg_marquardt_reaches_the_same_burns(hohmann):
    """The damped iteration on the same compiled Jacobian (the method is host-side: no new compile)."""
    import dataclasses

    prep, _ = hohmann
    lm = dataclasses.replace(prep, problem=dataclasses.replace(prep.problem, method="levenberg-marquardt",
                                                               max_iterations=30))
    res = tg.solve(lm)
    rel = res.values / np.array([DV1, DV2]) - 1
    print(f"Hohmann, Levenberg-Marquardt: {len(res.iterations) - 1} iterations, {res.evaluations} evaluations; "
          f"burns vs vis-viva {rel}")
    assert res.converged, res.message
    assert np.all(np.abs(rel) < 4e-11), rel


def test_an_unreachable_target_ends_with_a_status_and_the_best_point(hohmann):
    """The first burn bounded below what the transfer needs (2200 < 2334 m/s): no exception; the iteration
    stops with a status, at the bound, with the residuals of the best point found."""
    import dataclasses

    prep, _ = hohmann
    upper = prep.upper.copy()
    upper[0] = (2200.0 - 2000.0) / 100.0
    res = tg.solve(dataclasses.replace(prep, upper=upper))
    print(f"unreachable: {res.message}; values {res.values}; residuals {res.residual}")
    assert res.status in (1, 2) and not res.converged
    assert res.values[0] == pytest.approx(2200.0, rel=1e-15, abs=0)
    assert np.all(np.isfinite(res.residual)) and np.max(np.abs(res.residual)) > 1.0


# --- bad input: refused, naming the field, before any compile ---------------------------------------


def _problem(spec, **changes):
    base = tg.problem_from_deck(spec.targeting)
    return tg.TargetingProblem(**{**base.__dict__, **changes})


@pytest.mark.parametrize("vary, named", [
    (va.Vary("events.burn3.delta_v[0]"), "targeting.vary[0].path: events.burn3.delta_v[0]"),
    (va.Vary("solver.rtol"), "targeting.vary[0].path: solver.rtol"),
    (va.Vary("events.burn1.criteria[0].since"), "targeting.vary[0].path: events.burn1.criteria[0].since"),
])
def test_unknown_or_static_path_is_refused(hohmann_spec, nothing_compiles, vary, named):
    with pytest.raises(InputError) as err:
        tg.prepare(hohmann_spec, _problem(hohmann_spec, vary=(vary,)))
    assert named in str(err.value)


def test_unknown_achieve_quantity_is_refused(hohmann_spec, nothing_compiles):
    bad = va.Achieve("apoapsis_radus", 1.0, 1.0, event="burn2", side="minus")
    with pytest.raises(InputError, match=r"targeting\.achieve\[1\]\.quantity: unknown achieve quantity "
                                         r"'apoapsis_radus'.*did you mean 'apoapsis_radius'"):
        tg.prepare(hohmann_spec, _problem(hohmann_spec, achieve=(tg.problem_from_deck(hohmann_spec.targeting).achieve[0],
                                                                 bad)))


def test_unknown_achieve_event_is_refused(hohmann_spec, nothing_compiles):
    bad = va.Achieve("apoapsis_radius", 1.0, 1.0, event="burn9")
    with pytest.raises(InputError, match=r"targeting\.achieve\[0\]\.event: unknown event 'burn9'"):
        tg.prepare(hohmann_spec, _problem(hohmann_spec, achieve=(bad,)))


def test_an_event_named_end_is_that_event():
    """``event = "end"`` is the end of flight, unless the mission has an event of that name (the Hohmann decks do):
    then it is that event, whose t⁻ and jumps can be achieved; without one, a jump at the end is refused."""
    named, unnamed = ("start", "burn1", "end"), ("start", "burn1", "burn2")
    assert va.quantity_layout("a", "radius", "end", "minus", named) == (2, "minus", "radius")
    assert va.quantity_layout("a", "delta_v", "end", "plus", named) == (2, "plus", "delta_v")
    assert va.quantity_layout("a", "radius", "end", "minus", unnamed) == (-1, "minus", "radius")
    with pytest.raises(InputError, match=r"a\.event: 'delta_v' is a jump across an event \(t⁻ to t⁺\): name the"):
        va.quantity_layout("a", "delta_v", "end", "plus", unnamed)


def test_bounds_excluding_the_start_are_refused(hohmann_spec, nothing_compiles):
    vary = (va.Vary("events.burn1.delta_v[0]", 100.0, lower=2100.0, upper=2500.0),)
    with pytest.raises(InputError, match=r"targeting\.vary\[0\]: the bounds \[2100.0, 2500.0\] exclude the deck's "
                                         r"value 2000.0 of events.burn1.delta_v\[0\]"):
        tg.prepare(hohmann_spec, _problem(hohmann_spec, vary=vary))


@pytest.mark.parametrize("section, named", [
    ({"vary": [{"path": "events.burn1.delta_v[0]", "scale": -1.0}], "achieve": [{}]}, "targeting.vary[0].scale"),
    ({"vary": [{"path": "x"}], "achieve": [{"quantity": "mass", "desired": 1.0}]}, "targeting.achieve[0].tolerance"),
    ({"vary": [{"path": "x", "scael": 1.0}], "achieve": []}, "targeting.vary[0].scael"),
    ({"vary": [{"path": "x"}], "achieve": [{"quantity": "mass", "desired": 1.0, "tolerance": 1.0}],
      "method": "newtn"}, "targeting.method"),
])
def test_bad_targeting_section_is_refused(section, named):
    with pytest.raises(InputError) as err:
        tg.problem_from_deck(section)
    assert str(err.value).startswith(named), str(err.value)


# --- the reverse-mode Jacobian: a vary that moves nothing, and forward vs reverse ---------------------


@pytest.fixture(scope="module")
def hohmann_reverse(hohmann_spec):
    """Three varies (the two burns and the first burn's mass drop, which no achieved quantity depends on: the
    burns are impulsive velocity changes) for two achieves: the Jacobian by reverse mode."""
    problem = _problem(hohmann_spec, vary=tg.problem_from_deck(hohmann_spec.targeting).vary
                       + (va.Vary("events.burn1.delta_mass", 1.0),))
    prep = tg.prepare(hohmann_spec, problem)
    return prep, tg.value_and_jacobian(prep, np.zeros(3))


def test_a_vary_with_a_zero_jacobian_column_is_named(hohmann_reverse):
    prep, (_, jac, _) = hohmann_reverse
    assert prep.mode == "reverse"
    assert np.all(jac[:, 2] == 0.0) and np.all(np.any(jac[:, :2] != 0.0, axis=0))
    with pytest.raises(InputError, match=r"targeting\.vary\[2\]\.path: events\.burn1\.delta_mass does not affect "
                                         r"any achieved quantity"):
        tg.solve(prep)


FWD_REV_MARGIN = 3.0
"""jacfwd vs jacrev of the Hohmann residuals at the deck's start, relative per nonzero entry (d apoapsis at t⁻ of the
second burn / d second burn is zero in both), bounded by this times ``2 sqrt(n) eps``, ``n`` the accepted steps of
the recorded flight both modes differentiate.

Error model: on one recorded step sequence the two modes compute the same derivative in exact arithmetic, by
different sums (the tangents carried forward through the steps, the adjoint carried back); each step's rounding
adds ~eps relative to a propagation that is stable here (a two-body coast and impulses), and independent roundings
accumulate as ``sqrt(n) eps`` in each program (Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed.,
sec. 2.8, the statistical estimate; the worst case ``n eps`` is ~sqrt(n) times looser). The margin covers a
correlated part. An ulp move of the inputs, the probe test_mission_gradients uses, does not bound the gap here: with
the record held it moves some entries by nothing at all. Measured on the AMD EPYC: gaps 1.5e-15 to 3.6e-15. Seen to
fail: before the targeter used the recorded steps, each mode differentiated its own adaptive step sequence (the two
compiled programs' primal solves differ in the last bits, which flips accept/reject decisions) and the gap was
1.2e-9 and 2.7e-9 (first burn), 3.3e-11 (second burn)."""


def _recorded_steps(prep, x=None):
    """The accepted steps of ``prep``'s flight at scaled varies ``x`` (default: the deck's start), flown by the
    targeter's own recording program (a cache hit after any targeting evaluation)."""
    from flightsim_jax.executive import derivatives
    from flightsim_jax.executive.trajectory import record_steps

    x = jnp.zeros(len(prep.paths)) if x is None else jnp.asarray(x, dtype=float)
    program_of = jax.tree_util.Partial(tg._program_at, program=prep.program, c=prep.compiled)
    flown, _ = record_steps(derivatives.evaluate_at(program_of, x))
    return int(np.sum(np.maximum(np.asarray(flown.log.steps), 0)))


def _forward_reverse_bound(prep):
    """``(FWD_REV_MARGIN 2 sqrt(n) eps, n)``, ``n`` the accepted steps of ``prep``'s flight at the deck's start."""
    steps = _recorded_steps(prep)
    return FWD_REV_MARGIN * 2.0 * math.sqrt(steps) * np.finfo(float).eps, steps


def test_forward_and_reverse_jacobians_agree(hohmann, hohmann_reverse):
    prep_f, _ = hohmann
    r_f, jac_f, _ = tg.value_and_jacobian(prep_f, np.zeros(2))
    _, (r_r, jac_r, _) = hohmann_reverse
    jac_r = jac_r[:, :2]
    assert np.array_equal(jac_f == 0.0, jac_r == 0.0)  # the same structural zeros
    nonzero = jac_r != 0.0
    gap = np.abs(jac_f - jac_r)[nonzero] / np.abs(jac_r)[nonzero]
    bound, steps = _forward_reverse_bound(prep_f)
    primal = np.abs(r_f - r_r) * np.asarray(prep_f.compiled.tolerance) / np.asarray(prep_f.compiled.desired)
    print(f"Hohmann: primal gap (relative) {primal}; jacfwd vs jacrev, relative per nonzero entry: {gap}; bound "
          f"{bound:.3g} ({steps} recorded steps)")
    assert np.all(gap < bound), (gap, bound)


# --- the bundled mission, targeted --------------------------------------------------------------------


@pytest.fixture(scope="module")
def bundled():
    """The bundled deck's [targeting] section solved in Python (compiles the forward-mode Jacobian); ``steps``: the
    accepted steps of the flight at the solution."""
    spec = load_deck(BUNDLED)
    problem = tg.problem_from_deck(spec.targeting)
    prep = tg.prepare(spec, problem)
    res = tg.solve(prep)
    x = (res.values - np.asarray(prep.compiled.start)) / np.asarray(prep.compiled.scale)
    return dict(spec=spec, problem=problem, res=res, steps=_recorded_steps(prep, x))


@pytest.fixture(scope="module")
def bundled_cli(bundled):
    """``flightsim target --out`` (the same compiled Jacobian: a cache hit), then ``flightsim run`` of the written
    deck (its own forward-run program, with the output grid)."""
    import contextlib
    import csv
    import io
    import tempfile

    out = tempfile.mkdtemp(prefix="flightsim_target_")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc_target = cli.main(["target", str(BUNDLED), "--out", out])
    target_stdout = buf.getvalue()
    written = os.path.join(out, "four_stage_targeted.toml")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc_run = cli.main(["run", written, "--out", os.path.join(out, "run"), "--no-figures"])
    with open(os.path.join(out, "run", "summary.json")) as f:
        summary = json.load(f)
    with open(os.path.join(out, "run", "events.csv")) as f:
        events = {(row["event"], row["side"]): row for row in csv.DictReader(f)}
    return dict(rc_target=rc_target, target_stdout=target_stdout, written=written, rc_run=rc_run, summary=summary,
                events=events)


ROUNDING_MARGIN = 3.0
"""The margin on ``2 sqrt(n) eps |y|``, the rounding a flight of ``n`` accepted steps leaves in a state quantity of
size ``|y|`` (the radius, or the orbital speed for a velocity component), as :data:`FWD_REV_MARGIN` argues: each
step's rounding ~eps relative, independent roundings adding as ``sqrt(n)``, the factor 2 for the two sums being
compared. ``n`` is the whole flight's (an upper bound for the quantities at E5). Guidance closes the loop on the
ascent's rounding and the coasts are two-body, so nothing amplifies it by more than the margin here. Measured:
``flightsim run`` of the written deck against the targeter's recording flight, 9.3e-10 m (one ulp) at E5 and
3.7e-9 m at E9, against bounds of 2.0e-7 m and 8.0e-7 m. Seen to fail: with the deck's values written to 12
significant digits, the E9 radius moves 4.9e-5 m."""


def _rounding_walk(bundled):
    """Per achieve [m, m/s]: ``2 sqrt(n) eps |y|``, ``|y|`` the radius for a radius and the speed at that event
    (from its radial and horizontal velocity achieves) for a velocity component."""
    problem, achieved = bundled["problem"], bundled["res"].achieved
    by_key = {(a.event, a.quantity): v for a, v in zip(problem.achieve, achieved)}
    size = [by_key[(a.event, "radius")] if a.quantity == "radius"
            else math.hypot(by_key[(a.event, "radial_velocity")], by_key[(a.event, "horizontal_velocity")])
            for a in problem.achieve]
    return 2.0 * math.sqrt(bundled["steps"]) * np.finfo(float).eps * np.array(size)


def _achieved_bound(bundled):
    """Per achieve [m, m/s]: NEWTON_MARGIN x (the last Newton step's quadratic remainder + the rounding walk).

    Error model: with the exact Jacobian (of the flight on its recorded steps), a full Newton step ``s_k`` leaves the
    remainder ``r(x_k + s_k) = 1/2 H[s_k, s_k] + O(|s|^3)``, so in tolerance units ``|r_(k+1)| ~ |r_k| (|s_k| /
    |s_(k-1)|)^2``: the step before's remainder measures ``H`` along the steps. Below it sits the flight's rounding
    (:func:`_rounding_walk`), which no step removes. The estimate of ``H`` is a single sample, hence the margin."""
    res, problem = bundled["res"], bundled["problem"]
    its = res.iterations
    assert len(its) >= 3 and res.evaluations == len(its)  # two full Newton steps (no halving) to estimate from
    tolerance = np.array([a.tolerance for a in problem.achieve])
    quadratic = np.max(np.abs(its[-2].residual)) * (np.linalg.norm(its[-2].step) / np.linalg.norm(its[-3].step)) ** 2
    return NEWTON_MARGIN * (quadratic * tolerance + _rounding_walk(bundled))


NEWTON_MARGIN = 3.0
"""On :func:`_achieved_bound`'s estimate, which is normwise in tolerance units: the varies couple the two circles,
so the last step leaves a remainder of the same order (in tolerances) in every achieve, the largest at the
estimate and the others below it. Measured on the AMD EPYC after 3 iterations, in two runs of the same deck: the
estimate 4.6e-4 tolerances against 3.7e-4 and 2.1e-4 reached (the E5 radial velocity); the E9 radius 1.8e-6 m and
1.9e-6 m (1.9e-5 tolerances, against a rounding walk of 2.7e-7 m over the 513 steps). Seen to fail: with the
Jacobian scaled by 1.01 (linear convergence) the E9 radius ends 5.9e-4 m out, 13x the bound."""


def test_bundled_mission_reaches_both_circles(bundled):
    res, problem = bundled["res"], bundled["problem"]
    errors = res.achieved - np.array([a.desired for a in problem.achieve])
    bound = _achieved_bound(bundled)
    print(f"bundled mission: {res.message} after {len(res.iterations) - 1} iterations, {res.evaluations} "
          f"evaluations, compile {res.compile_seconds:.0f} s (load {os.getloadavg()}); achieved - desired: {errors}; "
          f"bound {bound} ({bundled['steps']} steps)")
    assert res.converged and len(res.iterations) - 1 <= 10
    assert np.all(np.abs(errors) <= bound), (errors, bound)


def _apsis_bound(bundled, event, delta):
    """[m] first-order bound on the apsis altitude errors of a near-circular orbit whose state at ``event`` misses
    the circle of radius R (speed V = sqrt(mu/R)) by ``delta`` = |dr|, |v_r|, |dv_h| (the achieve order), plus the
    rounding of the elements from the state.

    Linearised two-body orbit: ``da = 2 dr + 2 (R/V) dv_h``; ``e cos nu = r v_h^2/mu - 1 ~ dr/R + 2 dv_h/V`` and
    ``e sin nu = r v_h v_r/mu ~ v_r/V``; each apsis is ``a (1 -+ e)``, so its error is at most ``|da| + R e <= 3 |dr|
    + 4 (R/V) |dv_h| + (R/V) |v_r|``. The elements come from the state by ~8 roundings at a condition of ~2 (``2/r -
    v^2/mu`` cancels to ``1/a``; ``e`` cancels to its small value): ``16 eps R``. No margin: the bound is first-order
    exact (the neglected terms are O(e^2 R), 1e-19 m here), and one term dominates it, so it is nearly reached
    (measured at E5: 1.91e-6 m against 2.11e-6 m)."""
    desired = {a.quantity: a.desired for a in bundled["problem"].achieve if a.event == event}
    r, v = desired["radius"], desired["horizontal_velocity"]
    d_r, d_vr, d_vh = delta
    return 3.0 * d_r + 4.0 * (r / v) * d_vh + (r / v) * d_vr + 16.0 * np.finfo(float).eps * r


def test_flightsim_target_prints_the_table_and_run_reproduces_it(bundled, bundled_cli):
    """``flightsim target`` converges and writes the deck; ``flightsim run`` of that deck reproduces the targeted
    state quantities (within :data:`ROUNDING_MARGIN`'s model: two compiled programs may differ in the last bits),
    and its osculating apsides at t⁺ of E5 and E9 are on 185 km and 20 000 km within what its state's miss of each
    circle allows (:func:`_apsis_bound`; the miss itself is what the two bounds above hold)."""
    cli_out = bundled_cli
    assert cli_out["rc_target"] == 0, cli_out["target_stdout"]
    assert "status: converged" in cli_out["target_stdout"]
    assert "max|r|" in cli_out["target_stdout"]
    assert cli_out["rc_run"] == 0
    res, problem = bundled["res"], bundled["problem"]
    flown = []
    for a in problem.achieve:
        row = cli_out["events"][(a.event, "t+")]
        r = np.array([float(row[k]) for k in ("r_x", "r_y", "r_z")])
        v = np.array([float(row[k]) for k in ("v_x", "v_y", "v_z")])
        flown.append(float(STATE_QUANTITIES[a.quantity](r, v)))
    gap = np.array(flown) - res.achieved
    reproduced_bound = ROUNDING_MARGIN * _rounding_walk(bundled)
    print(f"flown - targeted (radius [m], radial and horizontal velocity [m/s]): {gap}; bound {reproduced_bound}")
    assert np.all(np.abs(gap) <= reproduced_bound), (gap, reproduced_bound)

    elements = {e["name"]: e["elements_plus"] for e in cli_out["summary"]["events"]}
    miss = np.abs(np.array(flown) - np.array([a.desired for a in problem.achieve]))
    for i, (name, h) in enumerate((("E5", 185.0e3), ("E9", 20.0e6))):
        da, dp = elements[name]["apoapsis_altitude"] - h, elements[name]["periapsis_altitude"] - h
        bound = _apsis_bound(bundled, name, miss[3 * i:3 * i + 3])
        print(f"flightsim run of the targeted deck, {name}: apsis altitude errors [m] {da:.3g}, {dp:.3g}; bound "
              f"{bound:.3g}")
        assert abs(da) <= bound and abs(dp) <= bound, (name, da, dp, bound)


# --- sensitivities ----------------------------------------------------------------------------------


def test_sensitivities_of_the_hohmann_deck(hohmann_spec):
    """Every numeric input of the Hohmann deck, one reverse-mode pass per output (the final semi-major axis and
    the radius at the second burn). Checked against vis-viva: after an impulsive burn at radius r to speed v,
    a = 1 / (2/r - v^2/mu), so da/dv = 2 v a^2 / mu; the radius at the second burn does not depend on it, and
    neither output on the mass drop."""
    from flightsim_jax.studies import sensitivity as sens

    t = sens.sensitivities(hohmann_spec, ("semi_major_axis@end", "radius@burn2-"))
    paths = list(t.paths)
    a, r = t.linearized_values  # vis-viva at the flight the derivatives are of (its recorded steps)
    v = math.sqrt(MU * (2 / r - 1 / a))
    j = paths.index("events.burn2.delta_v[0]")
    rel = t.jac[0, j] / (2 * v * a * a / MU) - 1
    print(f"{len(paths)} inputs resolved in {t.resolve_seconds:.1f} s ({len(t.skipped)} refused), derivatives "
          f"{t.derivative_seconds:.1f} s; da/d(dv2) vs vis-viva: {rel:.3g}\n" + sens.format_table(t, top=8))
    assert abs(rel) <= SENSITIVITY_RTOL
    assert t.jac[1, j] == 0.0
    assert np.all(t.jac[:, paths.index("events.burn1.delta_mass")] == 0.0)
    assert paths[t.ranking()[0]] == "initial.speed"  # a 1 % faster start moves both outputs most


def test_sensitivities_by_forward_mode_equal_reverse_mode(hohmann_spec, hohmann):
    """The same table by forward mode: the 20 inputs' directions in three calls of the shared forward program (8, 8
    and 4 padded to 8), against the reverse-mode table (one call, 2 cotangents padded to 8). Compared normwise per
    output, on the effects of a 100 % change of each input (of a unit change for inputs whose value is 0):
    ``max_j |dJ_ij x_j| / max_j |J_ij x_j|``. Entrywise relative gaps are meaningless here: several derivatives are
    zero by symmetry and come out as rounding noise (e.g. d a / d longitude, 1e-9 m/deg), in each mode different
    noise. Both reuse the programs the Hohmann targeting compiled. The bound is :data:`FWD_REV_MARGIN`'s error model
    (measured 3.5e-15 and 3.6e-15 here); entrywise, the zero-by-symmetry entries differ by up to 12x their own size
    (noise against noise), which is what the normwise comparison leaves out."""
    from flightsim_jax.studies import sensitivity as sens

    outputs = ("semi_major_axis@end", "radius@burn2-")
    rev = sens.sensitivities(hohmann_spec, outputs)
    fwd = sens.sensitivities(hohmann_spec, outputs, mode="forward")
    assert fwd.paths == rev.paths and len(fwd.paths) > 16  # three chunks of directions
    scale = np.where(rev.values != 0.0, np.abs(rev.values), 1.0)
    gap = np.max(np.abs(fwd.jac - rev.jac) * scale, axis=1) / np.max(np.abs(rev.jac) * scale, axis=1)
    bound, steps = _forward_reverse_bound(hohmann[0])  # the same flight, at the deck's values
    print(f"sensitivities, forward vs reverse mode, normwise per output: {gap}; bound {bound:.3g} ({steps} steps)")
    assert np.all(gap < bound), gap


SENSITIVITY_RTOL = 16 * np.finfo(float).eps
"""da/d(second burn) by reverse mode against vis-viva at the flight the derivatives are of (its recorded steps),
relative. Error model: the burn acts on the final state through the state jump alone, so both sides are short
closed-form chains: the reference ``2 v a^2 / mu``, with ``v`` from vis-viva, takes 8 roundings (``2/r``, ``1/a``,
their difference, ``x mu``, the square root, three products) and the reverse pass through vis-viva and the jump
about as many, at a condition of 2 (``2/r - 1/a`` cancels to ``1/a`` on the final circle): ``2 x 16 x eps/2``.
Measured: 2.2e-16. Against the adaptive flight's values instead, which differ by the solver tolerance, the gap is
1.75e-11."""


# --- batched targeting: dispersed samples, each retargeted, under one vmap ------------------------------

SPEED_SIGMA = 0.003
"""Relative 1-sigma of the dispersed initial speed of the batched Hohmann test (0.9 % at 3 sigma: orbits of
eccentricity up to ~2 %, so the first burn fires off the apsis, with a radial velocity)."""
BATCH = 6


def _kepler_state(v0, t):
    """Radius [m], speed [m/s] and cos(flight-path angle) at time t [s] on the two-body orbit that starts at R1
    with horizontal speed v0 (an apsis): Kepler's equation (M = E - e sin E, solved by Newton)."""
    energy = v0 * v0 / 2 - MU / R1
    a = -MU / (2 * energy)
    h = R1 * v0
    e = math.sqrt(max(0.0, 1 - h * h / (MU * a)))
    mean = math.sqrt(MU / a ** 3) * t + (0.0 if v0 >= math.sqrt(MU / R1) else math.pi)
    ecc = mean
    for _ in range(50):
        ecc -= (ecc - e * math.sin(ecc) - mean) / (1 - e * math.cos(ecc))
    r = a * (1 - e * math.cos(ecc))
    v = math.sqrt(MU * (2 / r - 1 / a))
    return r, v, h / (r * v)


def _analytic_burns(v0):
    """The two tangential burns that take the dispersed orbit (start speed v0) to the circle R2: at 10 s (radius r,
    speed v, path angle gamma; the burn scales v and keeps gamma) to the speed whose apoapsis is R2 — energy and
    angular momentum: v'^2 (1 - (r cos gamma / R2)^2) = 2 mu (1/r - 1/R2) — then at that apoapsis to circular speed
    (vis-viva, a = R2): sqrt(mu / R2) - r v' cos gamma / R2."""
    r, v, cg = _kepler_state(v0, 10.0)
    v1 = math.sqrt(2 * MU * (1 / r - 1 / R2) / (1 - (r * cg / R2) ** 2))
    return v1 - v, math.sqrt(MU / R2) - r * v1 * cg / R2


@pytest.fixture(scope="module")
def batched(hohmann_spec):
    """The Hohmann deck's targeting under one vmap over BATCH samples of a dispersed initial speed (the jacfwd of
    the two-vary problem, vmapped: one compile)."""
    from flightsim_jax.studies import dispersions as disp

    dispersions = (disp.Normal("initial.speed", mode="scale", sigma=SPEED_SIGMA),)
    prep, dset = bt.prepare_batched(hohmann_spec, tg.problem_from_deck(hohmann_spec.targeting), dispersions)
    return prep, dset, bt.solve_batched(prep, dset, seed=11, samples=BATCH)


def test_batched_targeting_retargets_every_dispersed_sample(batched, hohmann_spec):
    """Every dispersed sample converges, and its burns lie on the analytic ones of its own orbit within
    :func:`_reference_bound` (the sample's own flight errors). Measured: 6/6 converged in 5 or 6 accepted steps, 9
    batched passes; the closest sample at 1/3.4 of its bound (first burn, 3.1e-12 relative)."""
    prep, _, res = batched
    speeds = np.asarray(res.dispersed[0])
    print(f"batched targeting of {BATCH} samples (compile + first pass {res.compile_seconds:.0f} s, total "
          f"{res.seconds:.0f} s, load {os.getloadavg()}):\n" + bt.format_batched(res))
    assert res.mode == "forward" and res.values.shape == (BATCH, 2)
    assert np.all(res.converged), res.status
    assert np.all(np.abs(res.residual) <= 1.0)
    assert np.std(speeds) > 0.5 * SPEED_SIGMA * math.sqrt(MU / R1)  # the samples are dispersed
    rel = np.array([np.array(res.values[i]) / np.array(_analytic_burns(float(speeds[i]))) - 1 for i in range(BATCH)])
    print(f"dispersed speeds - circular [m/s]: {speeds - math.sqrt(MU / R1)}\nburns vs analytic, relative:\n{rel}\n"
          f"iterations {res.iterations}")
    bounds = np.array([_reference_bound(tg.with_deck_value(hohmann_spec, "initial.speed", float(speeds[i])),
                                        prep.problem, res.values[i], res.residual[i],
                                        _analytic_burns(float(speeds[i])))[0] for i in range(BATCH)])
    print(f"bounds (:func:`_reference_bound`, per sample):\n{bounds}")
    assert np.all(np.abs(rel) <= bounds), (rel, bounds)
    assert 1 <= res.iterations.max() <= prep.problem.max_iterations


BATCHED_ULP_MOVES = tuple((j, k) for j in range(2) for k in (-3, -1, 1, 2))
"""Moves of the two varies (burn 1, burn 2), each by k units in the last place of its deck value, over which float64's
resolution of the batched residuals and Jacobians is measured, as ``test_mission_gradients.ULP_MOVES``."""
BATCHED_FWD_REV_MARGIN = 2.0
"""The batched reverse-mode residuals and Jacobian (``_batched_value_and_jacobian`` in reverse mode: ``jacrev`` under
``vmap``) against the batched forward-mode ones (the ``jacfwd`` the batched targeting above compiled), per entry,
are bounded by this times the sum of the two programs' resolutions of it.

Error model (``test_mission_gradients.FWD_REV_MARGIN``'s): both programs evaluate the same function (each sample's
flight with the deck's step control gives r and records its steps, J is that of the flight on those steps), so in
exact arithmetic they agree; each compiled program's rounding moves its result by up to its resolution, the largest
response to the :data:`BATCHED_ULP_MOVES` (for r, less the exact change ``J dx`` of the move; the Jacobian's exact
change over a few ulps is ~1e-16 relative), so the gap is at most the sum. The margin covers a rounding tail the
eight moves per sample did not reach.

Each move flies its own adaptive steps (the batched routine records them at every point), so a resolution holds the
step sequence's response to the last bits too: measured, burn 1 moved by -3 ulps changes J by 1.1e-8 and 3.0e-8
relative (d apoapsis, d semi-major axis) and r by 0.055 and 0.10 tolerance units, the other moves 1e-10 or less. The
bound is then 4.4e-8, 1.2e-7 and 5.3e-10 relative on J's nonzero entries (0.22 and 0.40 on r): a flip of the step
sequence between the two programs (the gap before the targeter used recorded steps, :data:`FWD_REV_MARGIN`) stays
inside it, a column off by 1e-6 does not. Measured gaps: r equal to the last bit (the two programs fly the same
adaptive steps), J 2.2e-15 relative at most."""


def _ulp_moved(prep, j, k):
    """Scaled varies that move vary ``j``'s deck value by ``k`` units in the last place (the others at the start)."""
    start, scale = np.asarray(prep.compiled.start), np.asarray(prep.compiled.scale)
    value = start[j]
    for _ in range(abs(k)):
        value = np.nextafter(value, math.copysign(math.inf, k))
    x = np.zeros(start.size)
    x[j] = (value - start[j]) / scale[j]
    return x


def _batched_rows(fn, batch, prep, dset, samples, xs, values, keys):
    """``fn`` (a batched value-and-Jacobian) at rows (sample, scaled varies), ``batch`` rows per call (the batch it
    was compiled for; the last call padded with the first row): ``(r, J, status, fired)``, one row each."""
    samples, xs = np.asarray(samples), np.asarray(xs)
    pad = (-samples.size) % batch
    samples, xs = np.concatenate([samples, samples[:1].repeat(pad)]), np.concatenate([xs, xs[:1].repeat(pad, 0)])
    parts = []
    for a in range(0, samples.size, batch):
        s = samples[a:a + batch]
        r, jac, (_, status, fired) = fn(jnp.asarray(xs[a:a + batch]), tuple(jnp.asarray(v[s]) for v in values),
                                        keys[s], prep.program, prep.compiled, dset.resolution)
        parts.append([np.asarray(q) for q in (r, jac, status, fired)])
    return [np.concatenate(q)[:samples.size - pad] for q in zip(*parts)]


def test_batched_reverse_mode_matches_batched_forward_mode(batched):
    """``_batched_value_and_jacobian`` in reverse mode (the batched targeting of a problem with more varies than achieves;
    ``jacrev`` through the logged summaries, which :mod:`~flightsim_jax.executive.derivatives` avoids) on two of the
    dispersed samples above, against the batched forward mode compiled there: the residuals and the Jacobian agree
    within the error model of :data:`BATCHED_FWD_REV_MARGIN`, with no NaN, and d apoapsis / d burn 2 is zero in both.

    ``jacrev`` reads one logged quantity per achieve; the other quantities' tables are not differentiated (the slot
    scan drops them), but the read quantity is, at every slot: one singular at another event's slot (where a
    single-case study reads the logged state instead) would give 0 x inf = NaN there. Neither of this deck's is."""
    prep, dset, _ = batched
    values = [np.asarray(v) for v in jax.device_get(disp.draw(dset, 11, np.arange(BATCH)))]
    keys = disp.draw_keys(11, np.arange(BATCH))
    n = len(prep.paths)
    moves = [(s, _ulp_moved(prep, j, k)) for j, k in BATCHED_ULP_MOVES for s in range(2)]
    samples = [0, 1] + [s for s, _ in moves]
    xs = [np.zeros(n), np.zeros(n)] + [x for _, x in moves]
    rows = {mode: _batched_rows(functools.partial(bt._batched_value_and_jacobian, mode=mode), batch, prep, dset,
                                samples, xs, values, keys) for mode, batch in (("forward", BATCH), ("reverse", 2))}
    resolution = {}
    for mode, (r, jac, status, fired) in rows.items():
        assert np.all(status == 0) and np.all(fired), (mode, status, fired)
        assert np.all(np.isfinite(r)) and np.all(np.isfinite(jac)), mode
        s = np.asarray(samples[2:])
        dx = np.asarray(xs[2:])
        r_moved = np.abs(r[2:] - r[s] - np.einsum("bij,bj->bi", jac[s], dx))
        with np.errstate(divide="ignore", invalid="ignore"):
            jac_moved = np.where(jac[s] != 0.0, np.abs(jac[2:] - jac[s]) / np.abs(jac[s]), 0.0)
        resolution[mode] = (np.max(r_moved, axis=0), np.max(jac_moved, axis=0))
    (r_f, jac_f, *_), (r_r, jac_r, *_) = rows["forward"], rows["reverse"]
    r_f, jac_f, r_r, jac_r = r_f[:2], jac_f[:2], r_r[:2], jac_r[:2]
    assert np.array_equal(jac_f == 0.0, jac_r == 0.0) and np.all(jac_r[:, 0, 1] == 0.0)
    nonzero = jac_r != 0.0
    gap_r = np.abs(r_f - r_r)
    gap_jac = np.where(nonzero, np.abs(jac_f - jac_r) / np.where(nonzero, np.abs(jac_r), 1.0), 0.0)
    bound_r = BATCHED_FWD_REV_MARGIN * (resolution["forward"][0] + resolution["reverse"][0])
    bound_jac = BATCHED_FWD_REV_MARGIN * (resolution["forward"][1] + resolution["reverse"][1])
    print(f"batched reverse vs forward, two samples: |r gap| {gap_r} (bound {bound_r}) [tolerance units]; "
          f"J gap, relative per entry {gap_jac} (bound {bound_jac}); resolution {resolution}")
    assert np.all(gap_r <= bound_r), (gap_r, bound_r)
    assert np.all(gap_jac[nonzero] < np.broadcast_to(bound_jac, gap_jac.shape)[nonzero]), (gap_jac, bound_jac)


def test_batched_targeting_flies_each_sample_with_its_monte_carlo_key(hohmann_spec, monkeypatch):
    """Each retargeted sample flies the Program its Monte Carlo sample flies: its dispersed values and its trajectory
    key (``dispersions.sample_key(seed, i)``, its sensors' noise). The batched evaluation is replaced by a recorder
    that reports every sample converged, so nothing is compiled."""
    from flightsim_jax.studies import dispersions as disp

    dispersions = (disp.Normal("initial.speed", mode="scale", sigma=SPEED_SIGMA),)
    prep, dset = bt.prepare_batched(hohmann_spec, tg.problem_from_deck(hohmann_spec.targeting), dispersions)
    seen = {}

    def recorder(x, values, keys, program, compiled, resolution, mode):
        seen.update(values=values, keys=keys)
        b, m = x.shape[0], len(prep.problem.achieve)
        return (jnp.zeros((b, m)), jnp.ones((b, m, x.shape[1])),
                (jnp.zeros((b, m)), jnp.zeros(b, jnp.int32), jnp.ones(b, bool)))

    monkeypatch.setattr(bt, "_batched_value_and_jacobian", recorder)
    indices = np.array([3, 8, 5])
    res = bt.solve_batched(prep, dset, seed=11, indices=indices)
    assert np.all(res.converged)
    np.testing.assert_array_equal(np.asarray(seen["keys"]), np.asarray(disp.draw_keys(11, indices)))
    np.testing.assert_array_equal(np.asarray(seen["values"][0]), np.asarray(disp.draw(dset, 11, indices)[0]))
    program = disp.sample_program(dset.resolution, prep.program, [v[1] for v in seen["values"]], seen["keys"][1])
    np.testing.assert_array_equal(np.asarray(program.key), np.asarray(disp.sample_key(11, 8)))


# --- the notebook -------------------------------------------------------------------------------------------------


def test_targeting_notebook_executes(hohmann, bundled):
    """``notebooks/targeting.ipynb`` runs top to bottom: the Hohmann targeting and optimisation and the bundled
    mission targeted all report convergence, and it draws its figure. It runs in this process
    (:mod:`notebook_kernel`), so its calls reuse the programs compiled for the fixtures it names (and for
    test_optimization.py, in this worker too); the precision of its results is the business of the tests here and
    in test_optimization.py, which solve the same decks."""
    from notebook_kernel import NOTEBOOKS, execute, texts_and_images

    outputs, images = texts_and_images(execute(NOTEBOOKS / "targeting.ipynb"))
    assert "converged after" in outputs and "converged (feasible optimum)" in outputs, outputs
    assert f"four-stage mission: converged after {len(bundled['res'].iterations) - 1} iterations" in outputs, outputs
    assert images == 1
