r"""The jamming threshold: folds of the stable branch of flowing states.

At $H = H_{stop}(\theta)$ the stable flowing state is born with its unstable partner at a
fold of the shooting residual: $F = 0$ and $\partial F/\partial x = 0$ together ($x = \log t_H$).
The 2x2 fold system is solved by damped Newton with the Jacobian from forward-mode autodiff
(second derivatives through diffrax), in unknowns $(x, \log H)$ at fixed theta (`h_stop`) or
$(x, \theta)$ at fixed H (`theta_stop`).

The system has other solutions: folds of the small-$t_H$ branches, at other H. The initial
guess therefore comes from an ascending sweep over H (or theta): at each grid value the
largest root is refined and its linear stability computed; the first grid value with a
stable state brackets the fold, bisection narrows the bracket, and Newton starts from the
top of the F-hump of the stable pair at its upper end.
Gradients come from the implicit function theorem on the fold system.
"""

import functools as ft

import equinox as eqx
import jax
import jax.numpy as jnp

from ._bulk import theta_inf_rad
from ._results import RESULTS
from ._shooting import _value_and_slope, bracketed_newton, scan_residual
from ._stability import leading_eigenvalue


def _split(u, fixed, mode):
    """(x, H, theta) from the unknowns u = (x, y) and the fixed variable."""
    if mode == "H":  # unknowns (x, log H), theta fixed
        return u[0], jnp.exp(u[1]), fixed
    return u[0], fixed, u[1]  # unknowns (x, theta), H fixed


def fold_system(u, fixed, params, options, mode):
    x, H, theta = _split(u, fixed, mode)
    value, slope = _value_and_slope(x, H, theta, params, options)
    return jnp.stack([value, slope])


def _fold_newton(u0, fixed, params, options, mode):
    """Newton on the fold system from u0, steps capped at one e-fold in tH and in H (or 2
    degrees in theta). Returns (u, converged, J), J the Jacobian at the last iterate."""
    G = ft.partial(fold_system, fixed=fixed, params=params, options=options, mode=mode)
    cap = jnp.array([1.0, 1.0 if mode == "H" else 0.035])

    def body(state):
        k, u, _, _, _ = state
        g, J = G(u), jax.jacfwd(G)(u)
        step = jnp.linalg.solve(J, g)
        finite = jnp.all(jnp.isfinite(step))
        step = jnp.where(finite, step, jnp.zeros_like(step))
        step = step / jnp.maximum(1.0, jnp.max(jnp.abs(step) / cap))
        done = (jnp.max(jnp.abs(step)) < 1e-11) | ~finite
        return k + 1, u - step, done & finite, J, g

    def cond(state):
        return (state[0] < options.fold_iters) & ~state[2]

    init = (0, u0, jnp.asarray(False), jnp.eye(2), jnp.full(2, jnp.inf))
    _, u, done, J, g = jax.lax.while_loop(cond, body, init)
    converged = done & jnp.all(jnp.isfinite(u)) & (jnp.linalg.norm(g) < 1e-7)
    return u, converged, J


@ft.partial(jax.custom_jvp, nondiff_argnums=(3, 4))
def implicit_fold(u_star, fixed, params, options, mode):
    """Identity on a solution u* of the fold system; the derivative is the implicit function
    theorem's, du* = -J_u^{-1} (dG/d(fixed, params)) d(fixed, params), with the coefficient
    matrix formed explicitly so that reverse mode can transpose it."""
    return u_star


@implicit_fold.defjvp
def _implicit_fold_jvp(options, mode, primals, tangents):
    u_star, fixed, params = primals
    _, dfixed, dparams = tangents
    u_star = jax.lax.stop_gradient(u_star)
    G = lambda u, f, p: fold_system(u, f, p, options, mode)  # noqa: E731
    J = jax.jacfwd(G, argnums=0)(u_star, fixed, params)
    Gp = jax.jacfwd(G, argnums=(1, 2))(u_star, fixed, params)
    ok = jnp.all(jnp.isfinite(J)) & (jnp.abs(jnp.linalg.det(J)) > 0)
    Jinv = jnp.where(ok, jnp.linalg.inv(jnp.where(ok, J, jnp.eye(2))), 0.0)
    coef = jax.tree_util.tree_map(
        lambda g: jnp.where(jnp.isfinite(g), -jnp.tensordot(Jinv, g, axes=1), 0.0), Gp
    )
    du = jax.tree_util.tree_reduce(
        jnp.add, jax.tree_util.tree_map(lambda c, d: c * d, coef, (dfixed, dparams))
    )
    return u_star, du


class _Bracket(eqx.Module):
    u0: jax.Array  # Newton's start (x, y)
    y_lo: jax.Array  # grid value below the fold (no stable state)
    y_hi: jax.Array  # first grid value with a stable state
    found: jax.Array


def _top_pair(H, theta, params, options):
    """On a coarse x scan: the largest root, whether it is stable, and the top of its hump."""
    xs, f, usable = scan_residual(H, theta, params, options)
    f = jnp.where(usable, f, -jnp.inf)
    down = (f[:-1] > 0) & (f[1:] <= 0)  # + to -: the upper root of a pair
    idx = jnp.arange(xs.shape[0] - 1)
    i = jnp.max(jnp.where(down, idx, -1))
    has = i >= 0
    i = jnp.maximum(i, 0)
    root = bracketed_newton(xs[i], xs[i + 1], f[i], H, theta, params, options)
    lam = leading_eigenvalue(root.x, H, theta, params, options)
    stable = has & root.converged & (lam < 0)
    # the positive run of F ending at i: its maximum is near the fold of this pair
    j = jnp.arange(xs.shape[0])
    last_neg = jnp.max(jnp.where((j <= i) & (f <= 0), j, -1))
    in_run = (j > last_neg) & (j <= i)
    x_top = xs[jnp.argmax(jnp.where(in_run, f, -jnp.inf))]
    return stable, x_top


def _bracket(fixed, params, options, mode) -> _Bracket:
    """The first value of y = log H (or theta) with a stable state, on an ascending coarse
    grid, then narrowed by bisection.

    The grid is swept in ascending order and the sweep stops at the first stable state
    (`lax.while_loop`): the thick (expensive) end of the H grid is integrated only when the
    fold lies there, and no lane waits for the slowest grid value, as a vmapped grid did
    (4x slower). `Options.fold_bisections` halvings of the bracketing interval follow, each
    keeping the half whose upper end is stable.
    """
    n = options.fold_grid
    if mode == "H":
        ys = jnp.linspace(jnp.log(0.05), jnp.log(options.H_max), n)
        top = lambda y: _top_pair(jnp.exp(y), fixed, params, options)  # noqa: E731
    else:
        lo = theta_inf_rad(jax.lax.stop_gradient(params))
        # denser near theta_inf, where theta_stop(H) of thick layers lies
        ys = lo + (jnp.deg2rad(85.0) - lo) * jnp.linspace(1e-3, 1.0, n) ** 2
        top = lambda y: _top_pair(fixed, y, params, options)  # noqa: E731

    def sweep_cond(carry):
        k, stable, _ = carry
        return (k < n) & ~stable

    def sweep(carry):
        k, _, _ = carry
        stable, x_top = top(ys[k])
        return k + 1, stable, x_top

    k, hit, x_hi = jax.lax.while_loop(sweep_cond, sweep, (0, jnp.asarray(False), jnp.asarray(0.0)))
    k = k - 1  # the grid value last evaluated: the first stable one when hit
    # a stable state at the lowest grid value is not a bracket
    found = hit & (k > 0)
    y_lo, y_hi = ys[jnp.maximum(k - 1, 0)], ys[k]

    def bisect(_, carry):
        y_lo, y_hi, x_hi = carry
        mid = 0.5 * (y_lo + y_hi)
        stable, x_top = top(mid)
        return (
            jnp.where(stable, y_lo, mid),
            jnp.where(stable, mid, y_hi),
            jnp.where(stable, x_top, x_hi),
        )

    y_lo, y_hi, x_hi = jax.lax.cond(
        found,
        lambda: jax.lax.fori_loop(0, options.fold_bisections, bisect, (y_lo, y_hi, x_hi)),
        lambda: (y_lo, y_hi, x_hi),
    )
    return _Bracket(u0=jnp.stack([x_hi, y_hi]), y_lo=y_lo, y_hi=y_hi, found=found)


def _solve_fold(fixed, params, options, mode, u0=None, y_lo=None, y_hi=None):
    if u0 is None:
        br = _bracket(fixed, params, options, mode)
        u0, y_lo, y_hi, found = br.u0, br.y_lo, br.y_hi, br.found
    else:
        found = jnp.asarray(True)
    u, converged, J = _fold_newton(jax.lax.stop_gradient(u0), fixed, params, options, mode)
    # The bracket's upper end is certain (a stable state was found there); its lower end is
    # not (just above a fold the pair is too narrow for the coarse scan), so allow a margin.
    width = y_hi - y_lo
    inside = (u[1] >= y_lo - 4.0 * width - 1e-6) & (u[1] <= y_hi + 1e-6)
    # A birth of the pair as H (or theta) grows: F has a maximum in x and rises with y.
    birth = (J[1, 0] < 0) & (J[0, 1] > 0)
    near = jnp.abs(u[0] - u0[0]) < 1.0
    ok = found & converged & inside & birth & near
    u = implicit_fold(jnp.where(ok, u, u0), fixed, params, options, mode)
    result = RESULTS.where(
        found, RESULTS.where(ok, RESULTS.successful, RESULTS.not_converged), RESULTS.beyond_range
    )
    return u, ok, found, result
