"""Error models of finite differences, shared by the tests that compare derivatives with them.

Central differences ``D(h) = (f(x + h) - f(x - h)) / 2h``, Richardson-extrapolated: ``R(h) = (4 D(h/2) - D(h)) / 3``
cancels the O(h^2) truncation of ``D``. Two things are left:

* **noise**: a flown value carries a noise ``delta`` that is not a smooth function of the input (adaptive step
  control, event-time bisection, rounding). If every value the difference uses is within ``delta`` of a smooth
  curve, ``R(h)`` is within ``3 delta / h`` of that curve's derivative: ``4 (2 delta) / (2 h/2) / 3 + (2 delta) /
  (2 h) / 3``. :func:`value_noise` measures ``delta`` on the machine it runs on (the residuals of a least-squares
  quartic through equispaced values over ``[x - h, x + h]``, the difference's own among them);
* **truncation**: the O(h^4) term of ``R(h)``, estimated by ``|R(h) - R(h/2)|`` (``R(h/2)``'s own is 16 times
  smaller), where the function is not linear over the step (a guided cut-off that moves with the input).
"""

import numpy as np


def central(value, x, h):
    return (value(x + h) - value(x - h)) / (2 * h)


def richardson(value, x, h):
    """Richardson extrapolation of central differences of ``value`` at ``x`` with steps ``h`` and ``h / 2``."""
    return (4 * central(value, x, 0.5 * h) - central(value, x, h)) / 3


def value_noise(value, x, h, points=17):
    """``delta``: the largest deviation of ``value`` (a scalar) from a smooth curve over ``[x - h, x + h]`` (the
    residuals of a least-squares quartic through ``points`` equispaced values; with 17, x +- h and x +- h/2 among
    them)."""
    s = np.linspace(-1.0, 1.0, points)
    f = np.array([value(x + h * si) for si in s])
    fit = np.polynomial.polynomial.Polynomial.fit(s, f, 4)
    return float(np.max(np.abs(f - fit(s))))
