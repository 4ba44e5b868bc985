"""Optimisation (issue 9): ``flightsim_jax.studies.optimization`` (SLSQP on exact JAX derivatives) and its command line.

One compiled program, shared through a module-scoped fixture: the forward-mode Jacobian of a two-body,
circle-to-circle transfer with impulsive burns (four varies, five stacked quantities). The bundled mission's
optimisation is too costly to compile here; it runs in ``benchmarks/bench_optimization.py``.
"""

import contextlib
import dataclasses
import io
import math
import os
import tomllib
from pathlib import Path

import numpy as np
import pytest

from flightsim_jax import InputError, cli
from flightsim_jax.mission.deck import parse_deck
from flightsim_jax.studies import optimization as op
from flightsim_jax.studies import vary_achieve as va

MU = 3.986004418e14  # [m^3/s^2]
R1, R2 = 7.0e6, 4.2e7  # circular orbit radii [m]
DV1 = math.sqrt(MU / R1) * (math.sqrt(2 * R2 / (R1 + R2)) - 1)  # Hohmann burns, vis-viva [m/s]
DV2 = math.sqrt(MU / R2) * (1 - math.sqrt(2 * R1 / (R1 + R2)))

HOHMANN_OPT = (Path(__file__).resolve().parents[1] / "notebooks" / "hohmann_optimization.toml").read_text()  # the notebook's
"""Circle R1 -> circle R2 with two impulsive burns (VNB frame), minimum total Δv (the sum of |v⁺ - v⁻| over both
burns). Free: the first burn (along the velocity), the second burn's along-velocity and in-plane (binormal)
components and where it fires (the inertial flight-path angle falling through a target: before or after the
transfer's apoapsis). Constrained: the final state on the circle R2 (radius, no radial velocity, circular
speed). A one-parameter family of feasible transfers (apoapsis >= R2, the second burn on R2 where the path
angle is the varied one, its radial component cancelling the radial velocity); for R2/R1 = 6 < 11.94 the
two-impulse optimum is Hohmann's: path angle 0, no binormal component, burns DV1, DV2 (vis-viva). Started
off it: (2300, 1500, 50) m/s, path angle 0.002 rad."""


@pytest.fixture(scope="module")
def hohmann_spec():
    return parse_deck(tomllib.loads(HOHMANN_OPT))


@pytest.fixture(scope="module")
def hohmann(hohmann_spec):
    prep = op.prepare(hohmann_spec, op.problem_from_deck(hohmann_spec.optimization))
    return prep, op.solve(prep)


TOTAL_RTOL = 7e-12
BURN_RTOL = 2.4e-11
"""Minimum total Δv and the burn split against Hohmann's (vis-viva), relative: 3x the worst of two measurements
(total 9.0e-13 and 2.26e-12; burns -1.6e-12 / 5.0e-12 and -1.1e-12 / 7.8e-12, the second after the targeter's
Jacobian moved to the recorded steps) after 18 SLSQP iterations, 25 evaluations; the issue asks 1e-6. The stop is
SLSQP's point where the objective changes by < ftol (1e-9 x 100 m/s) between two feasible iterates, so the last digits
move with last-bit changes of the executive and of the Jacobian: re-measured, not widened, when they do (with the
residual itself taken from the recorded-step flight the total was 4.6e-12, and the flown deck 1e-2 m off its circles,
which is why the residual stays the adaptive flight's)."""


def test_minimum_delta_v_transfer_is_hohmann(hohmann):
    prep, res = hohmann
    assert prep.mode == "forward"  # four varies, five stacked quantities (two terms, three constraints)
    print(f"SLSQP: {res.status_message} ({res.message}); {len(res.iterations) - 1} iterations, {res.evaluations} "
          f"evaluations, compile + first {res.compile_seconds:.1f} s (load {os.getloadavg()})")
    rel_total = res.objective / (DV1 + DV2) - 1
    rel = res.values[:2] / np.array([DV1, DV2]) - 1
    print(f"total Δv {res.objective!r} vs Hohmann {DV1 + DV2!r}: {rel_total:.3g}; burns {rel}; binormal "
          f"{res.values[2]:.3g} m/s, path angle {res.values[3]:.3g} rad; worst violation {res.violation:.3g}")
    assert res.converged and res.feasible, res.message
    assert abs(rel_total) < TOTAL_RTOL
    assert np.all(np.abs(rel) < BURN_RTOL), rel
    assert abs(res.values[3]) < 3e-9  # [rad] the second burn at the apoapsis (measured 7.2e-10)


def test_flightsim_optimize_prints_the_table_and_writes_the_deck(hohmann, tmp_path):
    """``flightsim optimize --out``: the same compiled Jacobian (an in-process cache hit), the iteration table, and
    a written deck whose varied values are the optimum (re-parsed, against Hohmann's burns)."""
    deck = tmp_path / "hohmann_opt.toml"
    deck.write_text(HOHMANN_OPT)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["optimize", str(deck), "--out", str(tmp_path / "out")])
    text = buf.getvalue()
    print(text)
    assert rc == 0, text
    assert "status: converged" in text and "objective" in text and "max viol." in text
    written = parse_deck(tomllib.loads((tmp_path / "out" / "hohmann_opt_optimized.toml").read_text()))
    burns = np.array([written.events[1].delta_v[0], written.events[3].delta_v[0]])
    assert np.all(np.abs(burns / np.array([DV1, DV2]) - 1) < BURN_RTOL), burns
    assert written.optimization == parse_deck(tomllib.loads(HOHMANN_OPT)).optimization


def test_iteration_limit_ends_with_a_status_and_the_best_feasible_point(hohmann):
    """Six SLSQP iterations (from the same start; no new compile): no exception, status "iteration limit", and the
    point returned is the best feasible one evaluated (iterations 3 to 6 are feasible, their objectives still
    falling along the flat direction, the second burn's path angle at ~0.002 rad): feasible, the lowest objective
    among the feasible iterates, above the optimum."""
    prep, best = hohmann
    short = dataclasses.replace(prep, problem=dataclasses.replace(prep.problem, max_iterations=6))
    res = op.solve(short)
    feasible = [it.objective for it in res.iterations if it.violation <= 1.0]
    print(f"6 iterations: {res.status_message} ({res.message}); objective {res.objective!r} (optimum "
          f"{best.objective!r}), violation {res.violation:.3g}, values {res.values}; feasible iterates' objectives "
          f"{feasible}")
    assert res.status == 1 and not res.converged
    assert res.feasible and res.violation <= 1.0
    assert res.objective > best.objective + 1e-3
    assert len(feasible) >= 2 and max(feasible) > min(feasible)
    assert res.objective <= min(feasible)


# --- bad input: refused, naming the field, before any compile ---------------------------------------


def _problem(spec, **changes):
    return dataclasses.replace(op.problem_from_deck(spec.optimization), **changes)


@pytest.mark.parametrize("change, named", [
    (dict(vary=(va.Vary("events.burn3.delta_v[0]"),)), r"optimization\.vary\[0\]\.path: events\.burn3"),
    (dict(vary=(va.Vary("events.burn1.delta_v[0]", 100.0, lower=2400.0),)),
     r"optimization\.vary\[0\]: the bounds \[2400.0, None\] exclude the deck's value 2300.0"),
    (dict(objective=op.Objective((op.Term("delta_vv", "burn1"),))),
     r"optimization\.objective\.terms\[0\]\.quantity: unknown achieve quantity 'delta_vv'.*did you mean 'delta_v'"),
    # (a jump at the end of flight is refused too, test_targeting.py's test_an_event_named_end_is_that_event: in
    # this deck "end" is an event, which a jump may be taken at)
    (dict(objective=op.Objective((op.Term("delta_v", "start"),))),
     r"optimization\.objective\.terms\[0\]\.event: the first event \(start\) has no t⁻, so no jump 'delta_v'"),
    (dict(constraints=(op.Constraint("radius", 1.0, equal=R2, lower=R1),)),
     r"optimization\.constraint\[0\]: give either equal or lower/upper"),
    (dict(constraints=(op.Constraint("radius", 1.0),)), r"optimization\.constraint\[0\]\.equal: missing"),
    (dict(constraints=(op.Constraint("radius", 1.0, event="burn9", upper=R2),)),
     r"optimization\.constraint\[0\]\.event: unknown event 'burn9'"),
])
def test_bad_problem_is_refused_before_compile(hohmann_spec, nothing_compiles, change, named):
    with pytest.raises(InputError, match=named):
        op.prepare(hohmann_spec, _problem(hohmann_spec, **change))


@pytest.mark.parametrize("section, named", [
    ({"vary": [{"path": "x"}]}, "optimization.objective: missing"),
    ({"vary": [{"path": "x"}], "objective": {"quantity": "mass", "sense": "maximise"}}, "optimization.objective.sense"),
    ({"vary": [{"path": "x", "scael": 1.0}], "objective": {"quantity": "mass"}}, "optimization.vary[0].scael"),
    ({"vary": [{"path": "x"}], "objective": {"quantity": "mass", "terms": []}}, "optimization.objective: give either"),
    ({"vary": [{"path": "x"}], "objective": {"quantity": "mass"}, "constraint": [{"quantity": "mass"}]},
     "optimization.constraint[0].tolerance: missing"),
    ({"vary": [{"path": "x"}], "objective": {"quantity": "mass"}, "method": "ipopt"}, "optimization.method"),
])
def test_bad_optimization_section_is_refused(section, named):
    with pytest.raises(InputError) as err:
        op.problem_from_deck(section)
    assert str(err.value).startswith(named), str(err.value)


def test_a_vary_that_moves_nothing_is_named(hohmann_spec, nothing_compiles):
    """The zero-column check on a Jacobian (as the first evaluation returns it): the column of the third vary is
    zero; it is named. (The Hohmann deck has no such vary among its four; a fifth would compile a new program.)"""
    prep = op.prepare(hohmann_spec, op.problem_from_deck(hohmann_spec.optimization))
    jac = np.ones((5, 4))
    jac[:, 2] = 0.0
    with pytest.raises(InputError, match=r"optimization\.vary\[2\]\.path: events\.burn2\.delta_v\[2\] affects "
                                         r"neither the objective nor any constraint"):
        op._check_columns(prep, jac)
