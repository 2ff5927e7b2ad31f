"""An independent oracle for the tests: the model written again from its equations, with
numpy and scipy alone. It imports nothing from jaxchute and is never started from one of
jaxchute's answers.

The steady equations, in reduced units (lengths in grain diameters), in the original
variables (p, t, q) with the heat flux q = (p + t)/sqrt(t) dt/dz:

    dp/dz = -cos(theta) p/(p + t)
    dt/dz = q sqrt(t)/(p + t)
    dq/dz = -a sigma^2/(g sqrt(t)) + b p sqrt(t),     sigma = tan(theta) (p - z0 cos(theta))
    g = (alpha^(beta-1) + alpha0^(beta-1)) alpha^(-beta)/(1 + alpha0^(beta-1)),
    alpha = t/(p + t),

with p(H) = z0 cos(theta), dt/dz = 0 at z = 0 and z = H. Shooting from the top with
t(H) = tH, the steady states are the roots of F(tH) = q(0)/sqrt(tH). A trajectory whose
temperature reaches 0 inside the layer keeps the flux it has there (the right-hand side of q
vanishes with t for beta > 1/2), so F stays continuous in tH.

The numerics differ from jaxchute's on purpose: other variables (t, not sqrt(t)), another
integrator (the Fortran DOP853 of `scipy.integrate.ode`, tolerance 1e-12), no event (t is
clipped at 0), brentq for roots, and a fold found by maximising F over tH and bisecting in H.

How the oracle itself was checked (by hand, when it was written):
- its dense scans at (H, theta) = (40, 22.5 deg) and (40, 26.5 deg) find 4 and 6 roots, as
  Fig. 2 of Bocquet, Errami & Lubensky (2002) shows; a tolerance ten times tighter moves
  the roots by < 4e-12 relative (< 4e-12 at H = 100 too);
- its stable state at H = 40, 22.5 deg is a fixed point of `scipy.integrate.solve_bvp`
  (collocation, tolerance 1e-10) started from its own shooting profile: t(H) moves by 4e-14;
- H_stop(22 deg) = 10.5676174088 (a fold near 36 would be a small-tH branch's),
  theta_inf = 19.7906 deg, the bulk bound computed from h(alpha) = (1 - alpha)/(alpha g)
  alone.
- A scan of F is not trusted in thick layers: at H = 100 F spans many decades and the scan
  misses pairs of roots (its theta_stop(100) from scratch lands on another fold, 0.3 deg
  off). There the oracle follows the fold from a thin layer (`theta_stop_continued`) and
  collocates states continued in H (`thick_guess`, `collocate`).
"""

import math

import numpy as np
from scipy.integrate import ode, solve_bvp, solve_ivp
from scipy.optimize import brentq, minimize_scalar

# the paper's parameters (Bocquet, Errami & Lubensky 2002, Fig. 2)
PAPER = dict(a=1.3, b=0.111, beta=1.5, alpha0=0.05, z0=0.5)


def _coefficients(theta, par):
    """The constants of the right-hand side: a, b, cos, tan, p(H) = z0 cos, beta - 1,
    alpha0^(beta-1) and the normalisation 1 + alpha0^(beta-1) of g."""
    c = math.cos(theta)
    e = par["beta"] - 1.0
    a0 = par["alpha0"] ** e
    return par["a"], par["b"], c, math.tan(theta), par["z0"] * c, e, a0, 1.0 + a0


def _field(theta, par, printed=False, scale=(1.0, 1.0, 1.0)):
    """d(p, t, q)/dz, each variable in units of its `scale`, as a plain-float function of
    (z, y) for the Fortran integrator (which takes one absolute tolerance for all). Written
    with `math` on floats, not as a wrapper of `_field_of_arrays`: the right-hand side is
    most of a shot's time, and numpy on three scalars is several times slower."""
    a, b, c, tan, p0, e, a0, norm = _coefficients(theta, par)
    sp, st, sq = scale

    def f(z, y):
        p, t, q = y[0] * sp, max(y[1] * st, 0.0), y[2] * sq
        s = p + t
        rt = math.sqrt(t)
        # 1/(g sqrt t) = norm alpha^beta/((alpha^(beta-1) + alpha0^(beta-1)) sqrt t)
        if rt > 0.0:
            alpha = t / s
            ae = alpha**e
            inv_g_sqrt_t = norm * alpha * ae / ((ae + a0) * rt)
        else:
            inv_g_sqrt_t = 0.0
        sigma = tan * (p - p0)
        return [
            -c * (t if printed else p) / s / sp,
            q * rt / s / st,
            (-a * sigma * sigma * inv_g_sqrt_t + b * p * rt) / sq,
        ]

    return f


def _field_of_arrays(theta, par, printed=False):
    """d(p, t, q)/dz as `_field`, for arrays of states y = (p, t, q) of any trailing shape
    (numpy, vectorised over a collocation mesh)."""
    a, b, c, tan, p0, e, a0, norm = _coefficients(theta, par)

    def f(z, y):
        p, t, q = y[0], np.maximum(y[1], 0.0), y[2]
        s = p + t
        rt = np.sqrt(t)
        alpha = t / s
        ae = alpha**e
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_g_sqrt_t = np.where(rt > 0.0, norm * alpha * ae / ((ae + a0) * rt), 0.0)
        sigma = tan * (p - p0)
        return np.stack(
            [-c * (t if printed else p) / s, q * rt / s, -a * sigma**2 * inv_g_sqrt_t + b * p * rt]
        )

    return f


def shoot(tH, H, theta, par=PAPER, printed=False, rtol=1e-12, dense=None):
    """q(0) of the trajectory from the top with t(H) = tH (theta in radians); with `dense`
    (depths descending from H), the state (p, t, q) at those depths instead."""
    c = math.cos(theta)
    # integrated in units of the scale of each variable (the Fortran integrator takes one
    # absolute tolerance for all components)
    scale = np.array([par["z0"] * c + c * H, tH, math.sqrt(tH) * (1.0 + H)])
    solver = ode(_field(theta, par, printed, scale)).set_integrator(
        "dop853", rtol=rtol, atol=1e-3 * rtol, nsteps=10**6
    )
    solver.set_initial_value(np.array([par["z0"] * c, tH, 0.0]) / scale, H)
    if dense is not None:
        out = [solver.y * scale]
        for z in dense[1:]:
            out.append(solver.integrate(z) * scale)
        return np.array(out)
    return float(solver.integrate(0.0)[2] * scale[2])


def residual(tH, H, theta, par=PAPER, printed=False, rtol=1e-12):
    """F(tH) = q(0)/sqrt(tH): its roots are the steady states."""
    return shoot(tH, H, theta, par, printed, rtol) / math.sqrt(tH)


class _Stiff(Exception):
    pass


def _scan(H, theta, par, printed, ts, rtol, max_evaluations=8000):
    """F at every tH of `ts`. All the trajectories are integrated together, as one system of
    3 len(ts) equations (`solve_ivp`'s DOP853; numpy evaluates the field of all at once),
    which is 3-10 times faster than one integration per point. Its step follows the hardest
    trajectory, though: where that needs more than `max_evaluations` evaluations (stiff
    cases such as theta = 89 deg or alpha0 = 1e-3), the scan is redone one point at a time.
    The signs of F from the joint and the pointwise integrations agreed at all 400 points of
    each of 11 matrix cases tried (values within 5e-7 relative)."""
    c = math.cos(theta)
    m = len(ts)
    scale = np.stack([np.full(m, par["z0"] * c + c * H), ts, np.sqrt(ts) * (1.0 + H)])
    field = _field_of_arrays(theta, par, printed)
    count = [0]

    def rhs(z, y):
        count[0] += 1
        if count[0] > max_evaluations:
            raise _Stiff
        return (field(z, y.reshape(3, m) * scale) / scale).ravel()

    y0 = np.stack([np.full(m, par["z0"] * c), ts, np.zeros(m)]) / scale
    try:
        sol = solve_ivp(rhs, (H, 0.0), y0.ravel(), method="DOP853", rtol=rtol, atol=1e-3 * rtol)
        if not sol.success:
            raise _Stiff
    except _Stiff:
        return np.array([residual(x, H, theta, par, printed, rtol) for x in ts])
    q0 = sol.y[:, -1].reshape(3, m)[2] * scale[2]
    return q0 / np.sqrt(ts)


def roots(H, theta, par=PAPER, printed=False, n=400, lo=1e-10, hi=1e3, rtol=1e-12, scan_rtol=1e-9):
    """Every sign change of F on a log scan of n points in tH, refined by brentq.

    The scan only brackets: it integrates at `scan_rtol` (the signs of F at 400 points
    agreed with those at 1e-12 at every case tried, F being off by at most 2e-7 relative),
    and brentq refines each bracket with F at `rtol`, one trajectory at a time. A bracket
    whose sign the scan got wrong (|F| below the scan's error at an end) makes brentq raise:
    a loud failure, never a wrong root."""
    ts = np.logspace(np.log10(lo), np.log10(hi), n)
    F = _scan(H, theta, par, printed, ts, max(rtol, scan_rtol))
    out = []
    for i in range(n - 1):
        if np.isfinite(F[i]) and np.isfinite(F[i + 1]) and np.sign(F[i]) != np.sign(F[i + 1]):
            f = lambda x: residual(x, H, theta, par, printed, rtol)  # noqa: E731
            # xtol relative to the bracket: an absolute 1e-16 left roots near 1e-11 (a
            # nearly jammed bottom) 1e-7 off
            out.append(brentq(f, ts[i], ts[i + 1], xtol=1e-15 * ts[i], rtol=1e-15))
    return np.array(out)


def _hump_max(H, theta, par, u_lo, u_hi):
    """max of F over log tH in [u_lo, u_hi], and where (bounded Brent search)."""
    res = minimize_scalar(
        lambda u: -residual(math.exp(u), H, theta, par, rtol=1e-13),
        bounds=(u_lo, u_hi),
        method="bounded",
        options={"xatol": 1e-10},
    )
    return -res.fun, res.x


def pair_at_hump(H, theta, par, u_lo, u_hi):
    """The two roots of F either side of its maximum over log tH in [u_lo, u_hi] (brentq
    between the maximum and each end), or None where the maximum is not above zero."""
    top, u = _hump_max(H, theta, par, u_lo, u_hi)
    if top <= 0:
        return None
    f = lambda v: residual(math.exp(v), H, theta, par, rtol=1e-13)  # noqa: E731
    return np.exp([brentq(f, u_lo, u, xtol=1e-15), brentq(f, u, u_hi, xtol=1e-15)])


def _fold(H_theta, par, lo, hi, centre, half):
    """The fold between lo (no top pair) and hi (a top pair whose hump is centred near
    log tH = centre) of one variable x (H or theta): the maximum of F over the hump is 0
    exactly at the fold (F = dF/dtH = 0), so bisect on its sign down to 1e-4 relative,
    re-centring the search window on each maximum, then brentq in x. `H_theta(x)` gives
    (H, theta) at x. Returns (tH, x)."""

    def top(x):
        return _hump_max(*H_theta(x), par, centre - half, centre + half)

    while abs(hi / lo - 1) > 1e-4:
        mid = 0.5 * (lo + hi)
        m, u = top(mid)
        if m > 0:
            hi, centre = mid, u
        else:
            lo = mid
    x = brentq(lambda x: top(x)[0], lo, hi, xtol=1e-14, rtol=1e-14)
    return math.exp(top(x)[1]), x


def _top_pair(H, theta, par, n):
    """The top pair of roots of F (its upper root is the stable state), or None."""
    r = roots(H, theta, par, n=n)
    return None if len(r) < 2 else r[-2:]


def _fold_on_grid(H_theta, par, grid, n):
    """The fold in one variable x (H or theta; `H_theta(x)` gives (H, theta)): the first
    point of `grid` where F has a top pair (a scan of n points), then `_fold` between it
    and the point before, centred on that pair's hump. None where no point has a pair."""
    for k, x in enumerate(grid):
        pair = _top_pair(*H_theta(x), par, n)
        if pair is not None:
            u_lo, u_hi = np.log(pair)
            centre, half = 0.5 * (u_lo + u_hi), 0.5 * (u_hi - u_lo) + 0.05
            return _fold(H_theta, par, grid[max(k - 1, 0)], x, centre, half)
    return None


def h_stop(theta, par=PAPER, H_lo=1.0, H_hi=200.0, n_grid=16, n=160):
    """(tH, H) of the fold where the stable pair is born at angle theta, from scratch, on a
    log grid of H; (nan, inf) where no layer of the grid flows."""
    out = _fold_on_grid(lambda H: (H, theta), par, np.geomspace(H_lo, H_hi, n_grid), n)
    return (math.nan, math.inf) if out is None else out


def theta_stop(H, par=PAPER, lo=None, hi=math.radians(40.0), n_grid=24, n=160):
    """(tH, theta) of the fold of the stable pair at thickness H, from scratch, on a grid of
    angles from theta_inf to `hi`. For thin layers only (see `theta_stop_continued`)."""
    grid = np.linspace(theta_inf(par) if lo is None else lo, hi, n_grid)
    out = _fold_on_grid(lambda th: (H, th), par, grid, n)
    return (math.nan, math.nan) if out is None else out


def theta_stop_continued(Hs, par=PAPER):
    """theta_stop along increasing thicknesses Hs: from scratch at Hs[0] (a thin layer,
    where a scan of F is reliable), then, at each next H, the fold of the same hump: the
    window of the maximum search is centred on the previous fold's tH, and the angle is
    bracketed below the previous theta_stop (theta_stop decreases with H). A scan of F
    cannot be trusted in thick layers: F spans many decades there and narrow pairs hide
    between scan points. Returns a list of (tH, theta)."""
    out = [theta_stop(Hs[0], par)]
    for H in Hs[1:]:
        tH, th = out[-1]
        half = 0.3

        def m(x, H=H, u=math.log(tH)):
            return _hump_max(H, x, par, u - half, u + half)[0]

        lo = th - 0.002
        while m(lo) > 0:
            lo -= 0.002
        out.append(_fold(lambda x, H=H: (H, x), par, lo, th, math.log(tH), half))
    return out


def theta_inf(par=PAPER):
    """The bulk bound (radians): tan^2 = b/(a max h), h(alpha) = (1 - alpha)/(alpha g)."""
    beta, alpha0 = par["beta"], par["alpha0"]

    def minus_h(u):
        alpha = math.exp(u)
        g = (alpha ** (beta - 1) + alpha0 ** (beta - 1)) * alpha**-beta
        g = g / (1 + alpha0 ** (beta - 1))
        return -(1 - alpha) / (alpha * g)

    res = minimize_scalar(minus_h, bounds=(-30, -1e-9), method="bounded", options={"xatol": 1e-12})
    return math.atan(math.sqrt(par["b"] / (par["a"] * -res.fun)))


def profile(tH, H, theta, par=PAPER, n=201):
    """(z, p, t, q) of the shooting trajectory of the steady state tH on n depths."""
    z = np.linspace(H, 0.0, n)
    y = shoot(tH, H, theta, par, dense=z)
    return z[::-1], y[::-1, 0], y[::-1, 1], y[::-1, 2]


def velocity(z, p, t, theta, par=PAPER, k=1.0):
    """v(z) = int_0^z k sigma/(g sqrt t) dz' on the given profile (cumulative trapezoid)."""
    alpha = t / (p + t)
    beta, alpha0 = par["beta"], par["alpha0"]
    g = (alpha ** (beta - 1) + alpha0 ** (beta - 1)) * alpha**-beta / (1 + alpha0 ** (beta - 1))
    dv = k * math.tan(theta) * (p - par["z0"] * math.cos(theta)) / (g * np.sqrt(t))
    return np.concatenate([[0.0], np.cumsum(0.5 * (dv[1:] + dv[:-1]) * np.diff(z))])


def collocate(H, theta, z, p, t, par=PAPER, tol=1e-10):
    """The steady state by collocation (`scipy.integrate.solve_bvp`) from the guess (z, p, t)
    (z ascending). Returns the solution object."""
    c = math.cos(theta)
    rhs = _field_of_arrays(theta, par)
    q = np.gradient(t, z) * (p + t) / np.sqrt(t)

    def bc(ya, yb):
        return np.array([ya[2], yb[2], yb[0] - par["z0"] * c])

    sol = solve_bvp(rhs, bc, z, np.vstack([p, t, q]), tol=tol, max_nodes=200000, bc_tol=1e-12)
    assert sol.success, sol.message
    return sol


def bvp(H, theta, tH, par=PAPER, tol=1e-10):
    """Collocation started from the oracle's own shooting profile of the root tH."""
    z, p, t, _ = profile(tH, H, theta, par)
    return collocate(H, theta, z, p, t, par, tol)


def thick_guess(H, theta, sol0, H0, par=PAPER, n=2001):
    """A guess (z, p, t) for a layer H > H0 from the collocated state `sol0` of thickness H0:
    alpha = t/(p + t) of its bottom half at the bottom, of its top half at the top, its
    mid-layer value in between; p from the momentum balance dp/dz = -cos(theta) (1 - alpha)
    and t = p alpha/(1 - alpha)."""
    z = np.linspace(0.0, H, n)

    def alpha0(zz):
        p, t, _ = sol0.sol(zz)
        return t / (p + t)

    alpha = np.where(
        z < 0.5 * H0,
        alpha0(np.minimum(z, 0.5 * H0)),
        np.where(z > H - 0.5 * H0, alpha0(np.clip(z - (H - H0), 0.5 * H0, H0)), alpha0(0.5 * H0)),
    )
    c = math.cos(theta)
    dp = c * (1 - alpha)
    down = np.concatenate([[0.0], np.cumsum(0.5 * (dp[1:] + dp[:-1]) * np.diff(z))])
    p = par["z0"] * c + down[-1] - down
    return z, p, p * alpha / (1 - alpha)


def _energy_on_nodes(T, H, theta, par):
    """The right-hand side E of the time-dependent energy equation,
    phi dt/dtau = d/dz[(p + t)/sqrt(t) dt/dz] + a sigma^2/(g sqrt t) - b p sqrt t,
    on the n + 1 nodes z_i = i H/n, for a batch of temperature columns T (shape (n + 1, m)),
    and the reduced density phi there. Finite differences on the nodes with half-width
    control volumes at both ends (zero flux through z = 0 and z = H); the pressure is slaved
    to t by dp/dz = -cos p/(p + t), p(H) = z0 cos, integrated down by the (implicit)
    trapezoidal rule, solved exactly at each node as a quadratic."""
    a, b, c, tan, p0, e, a0, norm = _coefficients(theta, par)
    n = T.shape[0] - 1
    h = H / n
    P = np.empty_like(T)
    P[n] = p0
    for i in range(n - 1, -1, -1):  # p_i - (h c/2) p_i/(p_i + t_i) = p_{i+1} + (h c/2) f_{i+1}
        r = P[i + 1] + 0.5 * h * c * P[i + 1] / (P[i + 1] + T[i + 1])
        t = T[i]
        B = t - 0.5 * h * c - r
        P[i] = 0.5 * (-B + np.sqrt(B * B + 4.0 * r * t))
    rt = np.sqrt(T)
    alpha = T / (P + T)
    ae = alpha**e
    source = -(-a * (tan * (P - p0)) ** 2 * norm * alpha * ae / ((ae + a0) * rt) + b * P * rt)
    K = (P + T) / rt
    flux = 0.5 * (K[1:] + K[:-1]) * (T[1:] - T[:-1]) / h  # at the n midpoints
    div = np.empty_like(T)
    div[1:-1] = (flux[1:] - flux[:-1]) / h
    div[0] = flux[0] / (0.5 * h)
    div[-1] = -flux[-1] / (0.5 * h)
    return div + source, P / (P + T)


def leading_eigenvalue(tH, H, theta, par=PAPER, n=400):
    """The largest real part of the spectrum of the energy equation linearised about the
    steady state tH (time in units where the heat capacity c = 1; stable when < 0).

    Written independently of jaxchute's `_stability`: nodes (not cells), the pressure by the
    trapezoidal rule (not RK4), the Jacobian by central differences (not autodiff), the
    spectrum by `scipy.linalg.eigvals`. Checked by hand when written: at (H, theta) =
    (40, 22.5 deg) the four roots give 0.766769, 0.827343, 0.119816, -0.316402 at n = 800;
    n = 200 is within 3e-4 relative of n = 800 at (40, 22.5) and (40, 26.5 deg) (second
    order in H/n); the stable root is the largest tH, as Fig. 2 of the paper says."""
    from scipy.linalg import eigvals

    return float(np.max(np.real(eigvals(stability_matrix(tH, H, theta, par, n)))))


def stability_matrix(tH, H, theta, par=PAPER, n=400):
    """diag(phi)^-1 dE/dt on the n + 1 nodes of `leading_eigenvalue` (see there)."""
    t = profile(tH, H, theta, par, n + 1)[2]
    eps = 1e-6 * t
    # columns t + eps e_j and t - eps e_j for every node j, evaluated in one batch
    plus = t[:, None] + np.diag(eps)
    minus = t[:, None] - np.diag(eps)
    E, _ = _energy_on_nodes(np.concatenate([plus, minus], axis=1), H, theta, par)
    J = (E[:, : n + 1] - E[:, n + 1 :]) / (2.0 * eps)
    _, phi = _energy_on_nodes(t[:, None], H, theta, par)
    return J / phi
