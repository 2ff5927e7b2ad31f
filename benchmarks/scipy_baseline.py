"""The model with scipy alone, the way a user would script it: no jaxchute solver code.

Original variables (p, t, q), `solve_ivp` (DOP853) shooting from the top, `brentq` for the
stable state, and a fold-Newton (`scipy.optimize.root`, finite-difference derivatives) for
H_stop with continuation along a curve. The baseline of `benchmarks/bench.py` (the tests'
reference is `tests/oracle.py`, written separately). Parameters are a dict with keys a, b,
beta, alpha0, z0 (consistent momentum balance).
"""

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, root

DEFAULT = dict(a=1.3, b=0.111, beta=1.5, alpha0=0.05, z0=0.5, k=1.0)


def g_of_alpha(alpha, beta, alpha0):
    return (
        (alpha ** (beta - 1) + alpha0 ** (beta - 1))
        * alpha ** (-beta)
        / (1 + alpha0 ** (beta - 1))
    )


def inv_g(alpha, beta, alpha0):
    """1/g, finite as alpha -> 0."""
    return (1 + alpha0 ** (beta - 1)) * alpha**beta / (alpha ** (beta - 1) + alpha0 ** (beta - 1))


def rhs(z, y, theta, par, printed=False):
    """y = (p, t, q) with q = (p + t)/sqrt(t) dt/dz; works on arrays (for solve_bvp)."""
    p, t, q = y
    t = np.maximum(t, 1e-30)  # trial steps past t = 0 (the event stops the trajectory there)
    c = np.cos(theta)
    sigma = np.tan(theta) * (p - par["z0"] * c)
    alpha = np.maximum(t / (p + t), 0.0)  # trial steps can overshoot p + t < 0
    ig = inv_g(alpha, par["beta"], par["alpha0"])
    dp = -c * (t if printed else p) / (p + t)
    dt = q * np.sqrt(t) / (p + t)
    dq = -par["a"] * sigma**2 * ig / np.sqrt(t) + par["b"] * p * np.sqrt(t)
    return np.array([dp, dt, dq])


def shoot(tH, H, theta, par=DEFAULT, printed=False, rtol=1e-11):
    """q(0) from the top with t(H) = tH. A trajectory that reaches t = 0 inside the layer is
    stopped there and gives the flux at that depth (positive, and continuous in tH)."""

    def hit(z, y, *a):
        return y[1] - 1e-14 * tH

    hit.terminal = True
    sol = solve_ivp(
        rhs,
        [H, 0.0],
        [par["z0"] * np.cos(theta), tH, 0.0],
        method="DOP853",
        rtol=rtol,
        atol=1e-14 * max(tH, 1e-3) if rtol <= 1e-11 else rtol * 1e-3 * max(tH, 1e-3),
        events=hit,
        args=(theta, par, printed),
    )
    if sol.status == 1:
        return sol.y_events[0][0][2]
    return sol.y[2, -1]


def _scaled(u, H, theta, par, rtol):
    """F = q(0)/sqrt(tH) at log tH = u (the residual whose roots are the steady states)."""
    return shoot(np.exp(u), H, theta, par, rtol=rtol) / np.exp(0.5 * u)


def _upper_crossing(H, theta, par, rtol, n_scan, lo, hi):
    """On a log scan of tH: the last + to - sign change of F (the upper root of the top pair,
    the stable state), as (u_lo, u_hi, u_top) with u_top the scan's maximum of that hump."""
    us = np.linspace(np.log(lo), np.log(hi), n_scan)
    F = np.array([_scaled(u, H, theta, par, rtol) for u in us])
    down = np.nonzero((F[:-1] > 0) & (F[1:] <= 0))[0]
    if len(down) == 0:
        return None
    i = down[-1]
    j = i
    while j > 0 and F[j - 1] > 0:
        j -= 1
    return us[i], us[i + 1], us[j + np.argmax(F[j : i + 1])]


def stable_state(H, theta_deg, par=DEFAULT, rtol=1e-10, n_scan=48, lo=1e-8, hi=1e3):
    """tH of the stable state from scratch: a log scan of F, then brentq on its last + to -
    sign change. NaN where there is none (jammed). No stability computation (the upper root
    of the top pair is taken to be the stable one)."""
    theta = np.deg2rad(theta_deg)
    br = _upper_crossing(H, theta, par, rtol, n_scan, lo, hi)
    if br is None:
        return np.nan
    u = brentq(lambda u: _scaled(u, H, theta, par, rtol), br[0], br[1], xtol=1e-13, rtol=1e-14)
    return float(np.exp(u))


def _fold_system(v, theta, par, rtol, h):
    """(F, dF/du) at (u, log H) = v, dF/du by a central difference of step h."""
    u, y = v
    H = np.exp(y)
    f0 = _scaled(u, H, theta, par, rtol)
    fp = _scaled(u + h, H, theta, par, rtol)
    fm = _scaled(u - h, H, theta, par, rtol)
    return np.array([f0, (fp - fm) / (2 * h)])


def fold_newton(v0, theta_deg, par=DEFAULT, rtol=1e-10, h=1e-4):
    """The fold (F = 0, dF/du = 0) in (u = log tH, log H) at fixed theta from the start v0,
    by `scipy.optimize.root` (MINPACK hybrid Newton, finite-difference Jacobian).
    Returns (tH, H, success)."""
    theta = np.deg2rad(theta_deg)
    sol = root(
        _fold_system, v0, args=(theta, par, rtol, h), method="hybr", options={"xtol": 1e-12}
    )
    return float(np.exp(sol.x[0])), float(np.exp(sol.x[1])), bool(sol.success)


def h_stop(theta_deg, par=DEFAULT, rtol=1e-10, n_grid=12, n_bisect=4, n_scan=48, H_max=200.0):
    """H_stop from scratch: an ascending log grid in H up to the first layer with a flowing
    state (a last + to - crossing of F), bisection of that bracket, then fold-Newton from the
    top of the hump. Returns (tH, H, success); (nan, inf, False) if nothing flows."""
    theta = np.deg2rad(theta_deg)
    ys = np.linspace(np.log(0.05), np.log(H_max), n_grid)

    def top(y):
        return _upper_crossing(np.exp(y), theta, par, rtol, n_scan, 1e-8, 1e3)

    for k, y in enumerate(ys):
        br = top(y)
        if br is not None:
            break
    else:
        return np.nan, np.inf, False
    if k == 0:
        return np.nan, np.nan, False
    y_lo, y_hi, u_top = ys[k - 1], y, br[2]
    for _ in range(n_bisect):
        mid = 0.5 * (y_lo + y_hi)
        br = top(mid)
        if br is None:
            y_lo = mid
        else:
            y_hi, u_top = mid, br[2]
    return fold_newton(np.array([u_top, y_hi]), theta_deg, par, rtol)


def hstop_curve(theta_deg, par=DEFAULT, rtol=1e-10):
    """H_stop at each angle by continuation from the steepest: `h_stop` from scratch at the
    first angle, then fold-Newton from the previous fold (from scratch again if it fails).
    Returns arrays (tH, H) in the order of `theta_deg`."""
    theta_deg = np.asarray(theta_deg, dtype=float)
    order = np.argsort(-theta_deg)
    tH = np.full(theta_deg.shape, np.nan)
    H = np.full(theta_deg.shape, np.nan)
    prev = None
    for i in order:
        ok = False
        if prev is not None:
            t, h, ok = fold_newton(prev, theta_deg[i], par, rtol)
            ok = ok and abs(np.log(h) - prev[1]) < 1.0
        if not ok:
            t, h, ok = h_stop(theta_deg[i], par, rtol)
        tH[i], H[i] = t, h
        prev = np.array([np.log(t), np.log(h)]) if ok else None
    return tH, H
