"""Input checks shared by models and input processing.

Checks run only on concrete values (at construction from Python/NumPy data); under ``jit``/``vmap`` the
leaves are tracers and the checks are skipped, since the values were checked when the model was built.
Messages name the field and say what was expected, so deck errors can prefix the deck path.
"""

import difflib
import numbers

import numpy as np
import jax


class InputError(ValueError):
    """Bad model or deck input. The message names the offending field.

    ``field`` is the name of that field as the raiser knew it (``"RocketEngine.isp_vac"``, a deck path) and
    ``problem`` the rest of the message (``"must be > 0 (got -302.0)"``), so that input processing can restate
    a model's complaint under the deck path the value came from.
    """

    def __init__(self, message: str, *, field: str | None = None, problem: str | None = None):
        super().__init__(message)
        self.field = field
        self.problem = problem


def fail(field: str, problem: str):
    """Raise the :class:`InputError` ``"<field> <problem>"`` (the one way the checks below complain)."""
    raise InputError(f"{field} {problem}", field=field, problem=problem)


def deck_error(path: str, problem: str) -> InputError:
    """The :class:`InputError` ``"<path>: <problem>"`` for a deck field (raise it)."""
    return InputError(f"{path}: {problem}", field=path, problem=problem)


def is_number(x) -> bool:
    """A real number (Python or NumPy), not a boolean."""
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_))


def deck_number(path, value, *, minimum=None, exclusive=False, integer=False):
    """``value`` as a finite number (an integer with ``integer``), ``> minimum`` (``exclusive``) or ``>= minimum``;
    else the :class:`InputError` ``"<path>: expected ..., got ..."``."""
    what = "an integer" if integer else "a finite number"
    if minimum is not None:
        what = f"{'an integer' if integer else 'a number'} {'>' if exclusive else '>='} {minimum:g}"
    ok = is_number(value) and np.isfinite(value) and (not integer or float(value) == round(float(value)))
    if ok and minimum is not None:
        ok = value > minimum if exclusive else value >= minimum
    if not ok:
        raise deck_error(path, f"expected {what}, got {value!r}")
    return int(value) if integer else float(value)


def deck_table(path, value, allowed=None, required=()):
    """``value`` checked to be a TOML table with only ``allowed`` keys (if given) and every ``required`` one
    (``path`` "" for the document itself)."""
    if not isinstance(value, dict):
        raise deck_error(path or "deck", f"expected a table, got {value!r}")
    if allowed is not None:
        for key in value:
            if key not in allowed:
                raise deck_error(f"{path}.{key}" if path else key,
                                 f"unknown key (allowed: {sorted(allowed)}){did_you_mean(key, allowed)}")
    for key in required:
        if key not in value:
            raise deck_error(f"{path}.{key}" if path else key, "missing")
    return value


def deck_choice(path, value, choices):
    """``value``, one of ``choices``; else the :class:`InputError` naming ``path`` (the nearest choice suggested)."""
    if value not in choices:
        raise deck_error(path, f"expected one of {list(choices)}, got {value!r}{did_you_mean(value, choices)}")
    return value


def deck_count(path, value) -> int:
    """``value``, an integer >= 1 (an iteration limit); else the :class:`InputError` naming ``path``."""
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise deck_error(path, f"expected an integer >= 1, got {value!r}")
    return value


ENTRY_POSITIVE = ("scale", "tolerance")
ENTRY_NUMBERS = ("lower", "upper", "desired", "equal", "weight")
ENTRY_STRINGS = ("path", "quantity", "event", "side")
"""The value kinds of a study section's entries (``[[targeting.vary]]``, ``[[optimization.constraint]]``, ...):
numbers > 0, finite numbers, strings."""


def deck_entry(path, table, allowed, required=()) -> dict:
    """One entry of a study section: ``table``'s keys checked (:func:`deck_table`) and its values by
    :data:`ENTRY_POSITIVE`, :data:`ENTRY_NUMBERS` and :data:`ENTRY_STRINGS`; returns the values (numbers as floats)."""
    deck_table(path, table, allowed, required)
    args = dict(table)
    for key in ENTRY_POSITIVE:
        if key in args:
            args[key] = deck_number(f"{path}.{key}", args[key], minimum=0.0, exclusive=True)
    for key in ENTRY_NUMBERS:
        if key in args:
            args[key] = deck_number(f"{path}.{key}", args[key])
    for key in ENTRY_STRINGS:
        if key in args and not isinstance(args[key], str):
            raise deck_error(f"{path}.{key}", f"expected a string, got {args[key]!r}")
    return args


def deck_entries(path, items, cls, allowed, required=(), *, non_empty=True) -> tuple:
    """An array of tables (``[[path]]``) -> a ``cls`` per entry, each checked by :func:`deck_entry`."""
    if not isinstance(items, list) or (non_empty and not items):
        raise deck_error(path, f"expected a {'non-empty ' if non_empty else ''}array of tables ([[{path}]]), got "
                               f"{items!r}")
    return tuple(cls(**deck_entry(f"{path}[{i}]", item, allowed, required)) for i, item in enumerate(items))


def did_you_mean(name, candidates) -> str:
    """``"; did you mean 'x'?"`` for the closest of ``candidates`` to ``name`` (``difflib``), else ``""``."""
    if not isinstance(name, str):
        return ""
    close = difflib.get_close_matches(name, [str(c) for c in candidates], n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def is_concrete(x) -> bool:
    """True when ``x`` is a Python/NumPy/JAX concrete value (not a tracer)."""
    return not isinstance(x, jax.core.Tracer)


def _value(x):
    return np.asarray(x) if is_concrete(x) else None


def check_finite(field: str, x) -> None:
    v = _value(x)
    if v is not None and v.dtype.kind in "fc" and not np.all(np.isfinite(v)):
        fail(field, f"must be finite (got {v.tolist()})")


def check_positive(field: str, x, *, allow_zero: bool = False) -> None:
    """Raise unless every element of ``x`` is > 0 (>= 0 with ``allow_zero``)."""
    v = _value(x)
    if v is None:
        return
    check_finite(field, v)
    bad = v < 0 if allow_zero else v <= 0
    if np.any(bad):
        op = ">= 0" if allow_zero else "> 0"
        fail(field, f"must be {op} (got {v.tolist()})")


def check_shape(field: str, x, shape: tuple) -> None:
    """Raise unless ``x`` has exactly ``shape`` (``-1`` matches any length)."""
    s = np.shape(x)
    ok = len(s) == len(shape) and all(e == -1 or e == a for e, a in zip(shape, s))
    if not ok:
        want = "(" + ", ".join("n" if e == -1 else str(e) for e in shape) + ("," if len(shape) == 1 else "") + ")"
        fail(field, f"must have shape {want} (got {s})")


def check_scalars(model, *names: str) -> None:
    """Raise unless each named field of ``model`` is a scalar (shape ``()``)."""
    for name in names:
        check_shape(f"{type(model).__name__}.{name}", getattr(model, name), ())


def check_index(field: str, i, n: int) -> None:
    """Raise unless ``i`` is an index into ``n`` items: ``0 <= i < n``."""
    v = _value(i)
    if v is not None and not np.all((v >= 0) & (v < n)):
        fail(field, f"must be an index 0 ... {n - 1} (got {v.tolist()})")


def check_increasing(field: str, x) -> None:
    """Raise unless the 1-D breakpoints ``x`` are strictly increasing."""
    v = _value(x)
    if v is None:
        return
    check_finite(field, v)
    if v.ndim != 1 or v.size < 2:
        fail(field, f"must be a 1-D table of at least 2 breakpoints (got shape {v.shape})")
    d = np.diff(v)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0))
        fail(field, f"must be strictly increasing; element {i + 1} ({v[i + 1]}) does not exceed element {i} ({v[i]})")


def check_unit_quaternion(field: str, q, tol: float = 1e-6) -> None:
    """Raise unless ``q`` is a length-4 unit quaternion (scalar first)."""
    check_shape(field, q, (4,))
    v = _value(q)
    if v is None:
        return
    check_finite(field, v)
    n = float(np.linalg.norm(v))
    if abs(n - 1.0) > tol:
        fail(field, f"must be a unit quaternion (|q| = 1 within {tol}); got |q| = {n:.9g}")
