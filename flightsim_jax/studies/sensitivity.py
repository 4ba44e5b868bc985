"""Sensitivities: derivatives of final quantities w.r.t. every numeric input of a deck (DESIGN 7).

Every numeric deck value (initial conditions, shared table values, criteria targets, model parameters and
state jumps, each array element on its own) is named by its deck path and resolved once to the Program leaves
it feeds; the chosen quantities (an event's t⁻/t⁺ summary, or the end of flight, as in targeting) are then
differentiated w.r.t. all of them at once by reverse mode (one backward pass per output quantity, whatever the
number of inputs), on the flight's recorded steps, through the mission's shared compiled reverse program
(:func:`flightsim_jax.executive.derivatives.output_jacobian`: the one targeting and optimisation use). Rows are
ranked by the largest effect of a 1 % change of the input (``0.01 |x| |dq/dx|``); inputs whose deck value is 0 have no relative scale and follow, ranked by |dq/dx|.
"""

import csv
import dataclasses
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import InputError, deck_error, did_you_mean
from ..executive import derivatives
from ..executive.trajectory import record_steps
from . import targeting as tg
from . import vary_achieve as va
from .paths import resolve_accepted

DEFAULT_OUTPUTS = ("apoapsis_altitude@end", "periapsis_altitude@end")


def parse_output(text: str) -> va.Achieve:
    """``QUANTITY@EVENT`` (t⁺), ``QUANTITY@EVENT-`` (t⁻) or ``QUANTITY@end`` -> an :class:`~.targeting.Achieve`
    (desired 0, tolerance 1: the derivative of the quantity itself)."""
    if text.count("@") != 1:
        raise deck_error("--of", f"expected QUANTITY@EVENT, QUANTITY@EVENT- or QUANTITY@end, got {text!r}")
    q, where = text.split("@")
    side = "minus" if where.endswith("-") else "plus"
    event = where.rstrip("-+")
    return va.Achieve(q, 0.0, 1.0, event=event, side=side)


def numeric_paths(spec) -> list[str]:
    """Every numeric value the deck gives, as a deck path (arrays element by element). Integer-valued model
    fields (stage indices) are left to the resolver to refuse."""
    paths = []

    def add(prefix, value):
        if isinstance(value, bool) or isinstance(value, str) or value is None:
            return
        if isinstance(value, (int, float)):
            paths.append(prefix)
        elif isinstance(value, (list, tuple)) and value and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                               for v in value):
            paths.extend(f"{prefix}[{i}]" for i in range(len(value)))

    for key, value in spec.initial.items():
        add(f"initial.{key}", value)
    for name, table in spec.tables.items():
        add(f"tables.{name}.values", table.get("values"))
    for e in spec.events:
        base = f"events.{e.name}"
        for j, c in enumerate(e.criteria):
            add(f"{base}.criteria[{j}].target", c.target)
        if any(float(v) != 0.0 for v in e.delta_v):
            add(f"{base}.delta_v", list(e.delta_v))
        if float(e.delta_mass) != 0.0:
            add(f"{base}.delta_mass", e.delta_mass)
        for slot, inp in e.inputs.items():
            for key, value in inp.params.items():
                add(f"{base}.{slot}.{key}", value)
    return paths


@dataclasses.dataclass
class SensitivityTable:
    """Derivatives ``jac[i, j] = d outputs[i] / d paths[j]`` [output units per deck unit] at ``values``, with the
    outputs' values, the paths the resolver refused (with why) and the times spent [s]. ``output_values`` are those
    of the flight with the deck's step control (what ``flightsim run`` flies); ``linearized_values`` those of the
    flight on its recorded steps, which ``jac`` differentiates (they differ by the solver's tolerance)."""

    paths: tuple
    values: np.ndarray
    outputs: tuple
    output_values: np.ndarray
    jac: np.ndarray
    skipped: list
    resolve_seconds: float  # resolving the paths (paths.resolve_accepted: the refused ones sorted out)
    derivative_seconds: float
    linearized_values: np.ndarray

    def effect(self) -> np.ndarray:
        """Change of each output for a 1 % change of each input, (m, n); nan for an input whose deck value is 0
        (no relative scale: only its derivative is reported)."""
        per = np.where(self.values != 0.0, 0.01 * np.abs(self.values), np.nan)
        return self.jac * per[None, :]

    def ranking(self) -> np.ndarray:
        """Input indices: those with a nonzero deck value by their 1 % effect, largest first (the max over outputs
        of the effect relative to that output's largest), then those whose value is 0 by |derivative| (relative
        likewise)."""
        def order(mat, cols):
            if not cols.size:
                return cols
            a = np.abs(mat[:, cols])
            norm = a / np.maximum(a.max(axis=1, keepdims=True), 1e-300)
            return cols[np.argsort(-norm.max(axis=0), kind="stable")]

        nonzero = np.flatnonzero(self.values != 0.0)
        zero = np.flatnonzero(self.values == 0.0)
        return np.concatenate([order(self.effect(), nonzero), order(self.jac, zero)])


class _Outputs(eqx.Module):
    event: tuple = eqx.field(static=True)
    side: tuple = eqx.field(static=True)
    quantity: tuple = eqx.field(static=True)


def _program_of(values, program, resolution: tg.Resolution):
    return resolution.apply(program, [values[i] for i in range(values.shape[0])])


def _outputs_of(result, o: _Outputs):
    return va.achieved_values(result, o.event, o.side, o.quantity, logged=False)[0]


_achieved = eqx.filter_jit(lambda result, o: va.achieved_values(result, o.event, o.side, o.quantity))


def sensitivities(spec, outputs=DEFAULT_OUTPUTS, paths=None, *, progress=None, mode="reverse") -> SensitivityTable:
    """Derivatives of ``outputs`` (``QUANTITY@EVENT`` strings) w.r.t. ``paths`` (default: every numeric deck
    value, :func:`numeric_paths`) at the deck's values; paths the resolver refuses are listed in ``skipped``.
    ``mode``: ``"reverse"`` (one pass per 8 outputs, whatever the number of inputs) or ``"forward"`` (one pass per
    8 inputs)."""
    from ..mission.build import build_mission

    spec = spec.without_output_grid()  # no output grid needed
    program = build_mission(spec)
    achieves = [parse_output(o) for o in outputs]
    # the achieve checks of targeting (quantity, event, side), with a dummy vary
    names = program.layout.event_names
    for i, a in enumerate(achieves):
        if a.quantity not in va.QUANTITIES:
            raise deck_error(f"--of[{i}]", f"unknown quantity {a.quantity!r} (quantities: {list(va.QUANTITIES)})"
                             f"{did_you_mean(a.quantity, va.QUANTITIES)}")
        if va.event_index(a.event, names) is None:
            raise deck_error(f"--of[{i}]", f"unknown event {a.event!r} (events: {list(names)} or 'end')")
    paths = numeric_paths(spec) if paths is None else list(paths)
    t0 = time.perf_counter()
    resolution, skipped = resolve_accepted(spec, paths, program)
    good = resolution.paths
    resolve_s = time.perf_counter() - t0
    if progress:
        progress(f"{len(good)} inputs resolved ({len(skipped)} refused) in {resolve_s:.1f} s; "
                 f"differentiating {len(achieves)} outputs by {mode} mode …")
    o = _Outputs(tuple(va.event_index(a.event, names) for a in achieves),
                 tuple(a.side for a in achieves), tuple(a.quantity for a in achieves))
    values = np.array([float(np.asarray(v)) for v in resolution.nominal])
    t1 = time.perf_counter()
    flown, record = record_steps(program)
    achieved, fired = jax.device_get(_achieved(flown, o))
    status = flown.status
    outputs_of = jax.tree_util.Partial(_outputs_of, o=o)
    jac, replayed = derivatives.output_jacobian(
        jax.tree_util.Partial(_program_of, program=program, resolution=resolution), jnp.asarray(values), outputs_of,
        record, mode)
    linearized = np.asarray(derivatives.evaluate_at(outputs_of, replayed))
    deriv_s = time.perf_counter() - t1
    if int(status) != 0 or not bool(fired):
        raise InputError(f"the mission does not complete (status {int(status)}) or an output's event did not fire")
    return SensitivityTable(tuple(good), values, tuple(outputs), np.asarray(achieved), np.asarray(jac), skipped,
                            resolve_s, deriv_s, linearized)


def format_table(t: SensitivityTable, top=25) -> str:
    """The ranked table: input, deck value, and per output d/dx and the effect of a 1 % change."""
    head = f"{'rank':>4}  {'input (deck path)':<44}{'value':>14}" + "".join(
        f"{'d ' + o + '/dx':>34}{'1 % effect':>12}" for o in t.outputs)
    lines = ["outputs: " + ", ".join(f"{o} = {v:.6g}" for o, v in zip(t.outputs, t.output_values)),
             f"resolved {len(t.paths)} inputs in {t.resolve_seconds:.1f} s; derivatives (compile + one reverse pass "
             f"per output) in {t.derivative_seconds:.1f} s", "", head, "-" * len(head)]
    eff = t.effect()
    for rank, j in enumerate(t.ranking()[:top], 1):
        lines.append(f"{rank:>4}  {t.paths[j]:<44}{t.values[j]:>14.6g}" + "".join(
            f"{t.jac[i, j]:>34.6e}" + (f"{eff[i, j]:>12.3e}" if np.isfinite(eff[i, j]) else f"{'(value 0)':>12}")
            for i in range(len(t.outputs))))
    if t.skipped:
        lines.append(f"\n{len(t.skipped)} deck values are not study inputs (refused by the resolver):")
        lines.extend(f"  {p}: {why}" for p, why in t.skipped)
    return "\n".join(lines)


def write_csv(path, t: SensitivityTable) -> None:
    """Every row, ranked: rank, path, value, then per output the derivative and the 1 % effect."""
    eff = t.effect()
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["rank", "path", "value"] + [c for o in t.outputs for c in (f"d({o})/dx", f"effect_1pct({o})")])
        for rank, j in enumerate(t.ranking(), 1):
            w.writerow([rank, t.paths[j], repr(float(t.values[j]))]
                       + [repr(float(x)) for i in range(len(t.outputs)) for x in (t.jac[i, j], eff[i, j])])
