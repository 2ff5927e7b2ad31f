"""Profile-likelihood intervals of a fit's free parameters.

Why profiles as well as the Gauss-Newton errors: the errors come from a quadratic model of
chi2 at the optimum, and along the directions the data hardly determine chi2 is far from
quadratic (it flattens out, or a parameter runs to a bound of its domain). The profile of
a parameter p is chi2 minimised over the other free parameters with p held fixed; its 68 %
interval is where it has risen by 1 (by chi2/dof when the data carry no uncertainties, as
the errors are scaled), and an interval that does not close within a factor e^5 of the
value says that the data do not bound the parameter on that side.

Each point of a profile is a short fit: the fit's own compiled step, with the profiled
parameter frozen (its column of the Jacobian zeroed, so the step leaves it alone) and
warm-started from the neighbouring point, folds included. The edge is bracketed by doubling
the offset from one standard error, then found by the secant method on sqrt(delta chi2),
which is linear in the offset where chi2 is quadratic.
"""

import numpy as np

from ._fit import _TRANSFORMS, _descend, _Descent, _dphys_dz, _Problem, _strong

_MAX_OFFSET = 5.0  # in the unconstrained variable: a factor e^5 for a, b, z0
_STEPS = 40  # per profile point


def _refit(problem: _Problem, start: _Descent, k, z_k, tol):
    """chi2 minimised with parameter k (index in z) held at z_k, from `start`."""
    frozen = (1.0 - problem.free_mask).at[k].set(1.0)
    z = start.z.at[k].set(z_k)
    d = _Descent(z, _strong(problem.optimizer.init(z)), start.us, [])
    d = _descend(problem, d, frozen, _STEPS, tol, lambda *a: None)
    out = problem.step(d.z, d.opt_state, d.us, frozen)
    if not bool(out[5]):  # a fold lost (by the descent too: then its repair failed here)
        return np.nan, d
    return float(out[3]) * problem.n_used, d


def _edge(problem, best: _Descent, k, sign, dz0, chi2_min, rise, tol, seen, tick=lambda: None):
    """The offset (unconstrained, signed) where the profile of k has risen by `rise`;
    +-inf where it does not within _MAX_OFFSET, NaN where a refit fails. Every refit's
    (offset, chi2, z) is appended to `seen`: the points of the profile; `tick()` after
    each."""
    z0 = float(best.z[k])
    lo, f_lo, warm = 0.0, -np.sqrt(rise), best
    dz = dz0
    while True:
        chi2, d = _refit(problem, warm, k, z0 + sign * dz, tol)
        seen.append((sign * dz, chi2, d.z))
        tick()
        if not np.isfinite(chi2):
            return np.nan
        f = np.sqrt(max(chi2 - chi2_min, 0.0)) - np.sqrt(rise)
        if f >= 0:
            break
        lo, f_lo, warm = dz, f, d
        if dz >= _MAX_OFFSET:
            return sign * np.inf
        dz = min(2.0 * dz, _MAX_OFFSET)
    hi, f_hi = dz, f
    for _ in range(4):  # secant, kept bracketed (regula falsi)
        x = hi - f_hi * (hi - lo) / (f_hi - f_lo)
        chi2, d = _refit(problem, warm, k, z0 + sign * x, tol)
        seen.append((sign * x, chi2, d.z))
        tick()
        if not np.isfinite(chi2):
            return np.nan
        f = np.sqrt(max(chi2 - chi2_min, 0.0)) - np.sqrt(rise)
        if abs(f) <= 1e-3 * np.sqrt(rise):
            return sign * x
        if f < 0:
            lo, f_lo, warm = x, f, d
        else:
            hi, f_hi = x, f
    return sign * (lo + hi) / 2


_LOWER = 1e-3  # a refit this far below the minimum (in units of the rise) is a new minimum


def profile_intervals(problem: _Problem, best: _Descent, stderr, chi2_min, s2, tol, tick=None):
    """(intervals, profiles, lower): name -> (low, high) in the parameter's own units, for
    each free parameter (`stderr` in the order of `problem.free`), see the module
    docstring; name -> (values, rise), the profile's points in the parameter's units,
    ascending, with the rise of chi2 over its minimum in units of `s2` (1 at the interval's
    ends); and the optimiser variables of the lowest refit if it lies below the minimum
    (by more than _LOWER s2: the fit found a local minimum), else None. `tick(name)` is
    called after each refit of the profile of `name` (a progress bar)."""
    if not np.isfinite(s2):  # no degrees of freedom to scale chi2 by: no interval
        return {name: (np.nan, np.nan) for name in problem.free}, {}, None
    tick = tick or (lambda name: None)
    slope = np.asarray(_dphys_dz(best.z))
    out, curves, lowest = {}, {}, (chi2_min - _LOWER * s2, None)
    for name, k, sd in zip(problem.free, problem.index, stderr):
        dz0 = float(np.clip(sd / abs(slope[k]), 1e-4, 1.0)) if slope[k] else 0.1
        ends, seen = [], [(0.0, chi2_min, best.z)]
        for sign in (-1.0, 1.0):
            dz = _edge(problem, best, k, sign, dz0, chi2_min, s2, tol, seen, lambda: tick(name))
            if np.isnan(dz):
                ends.append(dz)
            else:  # an open side (dz = +-inf) maps to the edge of the parameter's domain
                ends.append(float(_TRANSFORMS[name][1](best.z[k] + dz)))
        out[name] = tuple(ends)
        seen.sort(key=lambda point: point[0])
        dz = np.array([point[0] for point in seen])
        chi2 = np.array([point[1] for point in seen])
        values = np.array([float(_TRANSFORMS[name][1](best.z[k] + x)) for x in dz])
        curves[name] = (values, (chi2 - chi2_min) / s2)
        for _, c, z in seen:
            if np.isfinite(c) and c < lowest[0]:
                lowest = (c, z)
    return out, curves, lowest[1]
