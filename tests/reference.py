"""An independent implementation of the model in its original variables (p, t, q), with
scipy: no jaxchute solver code (the equations and the shooting residual are those of
`jaxchute._scipy_baseline`, the scipy baseline of the benchmarks). Used as the reference in
tests."""

import numpy as np
from scipy.integrate import solve_bvp
from scipy.optimize import brentq

# the model's equations and the shooting residual, in scipy alone (no jaxchute solver code)
from jaxchute._scipy_baseline import DEFAULT, g_of_alpha, rhs, shoot  # noqa: E402, F401


def roots(H, theta, par=DEFAULT, printed=False, n=400, lo=1e-10, hi=1e3):
    """All sign changes of the shooting residual on a dense log scan, refined by brentq."""
    ts = np.logspace(np.log10(lo), np.log10(hi), n)
    F = np.array([shoot(x, H, theta, par, printed) for x in ts])
    out = []
    for i in range(n - 1):
        if np.isfinite(F[i]) and np.isfinite(F[i + 1]) and np.sign(F[i]) != np.sign(F[i + 1]):
            out.append(
                brentq(
                    lambda x: shoot(x, H, theta, par, printed),
                    ts[i],
                    ts[i + 1],
                    xtol=1e-15,
                    rtol=1e-13,
                )
            )
    return np.array(out)


def bvp(H, theta, z_guess, t_guess, p_guess, par=DEFAULT, tol=1e-10):
    """The flowing state by collocation (scipy solve_bvp) from an initial guess."""

    def bc(ya, yb):
        return np.array([ya[2], yb[2], yb[0] - par["z0"] * np.cos(theta)])

    q_guess = np.gradient(t_guess, z_guess) * (p_guess + t_guess) / np.sqrt(t_guess)
    y0 = np.vstack([p_guess, t_guess, q_guess])
    sol = solve_bvp(
        lambda z, y: rhs(z, y, theta, par),
        bc,
        z_guess,
        y0,
        tol=tol,
        max_nodes=200000,
        bc_tol=1e-12,
    )
    assert sol.success, sol.message
    return sol


def fold(H0, tH0, theta, par=DEFAULT, rel=0.03):
    """The fold (F = 0, dF/dtH = 0) at fixed theta, nested: m(H) = max over tH (near tH0)
    of F is maximised by a bounded scalar search, then m(H) = 0 is solved by brentq for H
    in [H0 (1 - rel), H0 (1 + rel)]. Returns (tH, H)."""
    from scipy.optimize import minimize_scalar

    def m(H):
        res = minimize_scalar(
            lambda u: -shoot(np.exp(u), H, theta, par, rtol=1e-12) / np.exp(0.5 * u),
            bounds=(np.log(tH0) - 0.3, np.log(tH0) + 0.3),
            method="bounded",
            options={"xatol": 1e-9},
        )
        return -res.fun, np.exp(res.x)

    H = brentq(lambda H: m(H)[0], H0 * (1 - rel), H0 * (1 + rel), xtol=1e-12, rtol=1e-12)
    return m(H)[1], H


def theta_inf(par=DEFAULT):
    """The bulk bound by bounded scalar maximisation of h(alpha) in log alpha."""
    from scipy.optimize import minimize_scalar

    def minus_h(u):
        alpha = np.exp(u)
        return -(1 - alpha) / (alpha * g_of_alpha(alpha, par["beta"], par["alpha0"]))

    res = minimize_scalar(minus_h, bounds=(-30, -1e-9), method="bounded", options={"xatol": 1e-12})
    return np.rad2deg(np.arctan(np.sqrt(par["b"] / (par["a"] * -res.fun))))
