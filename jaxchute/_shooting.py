"""Shooting from the free top: the residual F(tH) and its roots.

Integration runs on zeta = 1 - z/H in [0, 1] (top to bottom), so H enters only through
`args` and never changes a shape: a new (H, theta) never recompiles.

F(tH) is the scaled bottom heat flux q(0)/sqrt(tH) of the trajectory started at the top with
t(H) = tH, q(H) = 0, p(H) = p0. Where the trajectory reaches t = 0 inside the layer, an event
stops it there and F is the flux at that depth. That flux is strictly positive (w = sqrt t can
only decrease towards the bottom with q > 0) and equals q(0) when the event depth reaches the
bottom, so F is continuous in tH and has no spurious roots there.
"""

import functools as ft

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

from ._model import top_pressure, vector_field
from ._options import Options


def _make_term(velocity: bool):
    def rhs(zeta, y, args):
        H, theta, params, w_scale = args
        dp, dw, dq, dv = vector_field(y[0], y[1], y[2], w_scale, theta, params)
        out = (-H * dp, -H * dw, -H * dq)
        if velocity:
            out = out + (-H * dv,)
        return out

    return dfx.ODETerm(rhs)


def _t_zero_event():
    # Terminate where w = sqrt(t) reaches 0 inside the layer; Newton locates the depth.
    return dfx.Event(
        cond_fn=lambda t, y, args, **kwargs: y[1],
        root_finder=optx.Newton(rtol=1e-12, atol=1e-12),
    )


def integrate_segment(
    zeta0,
    zeta1,
    y0,
    w_scale,
    H,
    theta,
    params,
    options: Options,
    *,
    saveat,
    velocity=False,
    adjoint=None,
):
    """Integrate the steady equations over zeta in [zeta0, zeta1] (downwards in z) from the
    scaled state y0 = (p, w/w_scale, q/w_scale[, v]); stops where w reaches 0."""
    return dfx.diffeqsolve(
        _make_term(velocity),
        options.solver,
        t0=zeta0,
        t1=zeta1,
        dt0=None,
        y0=y0,
        args=(H, theta, params, w_scale),
        saveat=saveat,
        stepsize_controller=dfx.PIDController(rtol=options.rtol, atol=options.atol),
        event=_t_zero_event(),
        max_steps=options.max_steps,
        adjoint=dfx.ForwardMode() if adjoint is None else adjoint,
        throw=False,
    )


def integrate_from_top(
    x, H, theta, params, options: Options, *, saveat, velocity=False, adjoint=None
):
    """Integrate the steady equations from the top with log t(H) = x.

    Returns the diffrax solution; its state is (p, w/sqrt(tH), q/sqrt(tH)[, -v + v(H)]).
    """
    y0 = (top_pressure(theta, params), jnp.ones_like(x), jnp.zeros_like(x))
    if velocity:
        y0 = y0 + (jnp.zeros_like(x),)
    return integrate_segment(
        0.0,
        1.0,
        y0,
        jnp.exp(0.5 * x),
        H,
        theta,
        params,
        options,
        saveat=saveat,
        velocity=velocity,
        adjoint=adjoint,
    )


class Residual(eqx.Module):
    """F(tH) at one trial top temperature."""

    value: jax.Array  # q(end)/sqrt(tH)
    reached_bottom: jax.Array  # False where t = 0 was reached inside the layer
    ok: jax.Array  # the integration succeeded (steps not exhausted)


def residual(x, H, theta, params, options: Options) -> Residual:
    """The shooting residual at log top temperature x (theta in radians)."""
    sol = integrate_from_top(x, H, theta, params, options, saveat=dfx.SaveAt(t1=True))
    ok = (sol.result == dfx.RESULTS.successful) | (sol.result == dfx.RESULTS.event_occurred)
    reached = sol.ts[-1] >= 1.0 - 1e-12
    return Residual(value=sol.ys[2][-1], reached_bottom=reached & ok, ok=ok)


def residual_value(x, H, theta, params, options):
    return residual(x, H, theta, params, options).value


def _value_slope_reached(x, H, theta, params, options):
    """F, dF/dx (forward mode) and whether the trajectory reached the bottom, in one solve."""

    def f(x_):
        r = residual(x_, H, theta, params, options)
        return r.value, r.reached_bottom

    value, slope, reached = jax.jvp(f, (x,), (jnp.ones_like(x),), has_aux=True)
    return value, slope, reached


def _value_and_slope(x, H, theta, params, options):
    value, slope, _ = _value_slope_reached(x, H, theta, params, options)
    return value, slope


class Root(eqx.Module):
    x: jax.Array  # log tH
    value: jax.Array  # F at x
    slope: jax.Array  # dF/dx at x: its size measures the conditioning of the root
    reached_bottom: jax.Array  # the trajectory from x reaches z = 0 with t > 0
    converged: jax.Array


def bracketed_newton(lo, hi, f_lo, H, theta, params, options: Options, xtol=1e-12) -> Root:
    """Newton's method on log tH safeguarded by the bracket [lo, hi] (F changes sign on it).

    A Newton step that would leave the bracket, or that does not shrink the step fast enough,
    is replaced by bisection (`rtsafe`), so every trial point stays inside the physical domain
    and inside the bracket. Newton's derivative comes from forward-mode autodiff through the
    integration.
    """
    lo, hi = jax.lax.stop_gradient((lo, hi))

    def body(state):
        k, lo, hi, f_lo, x, fx, dfx_, _, dx_old, done = state
        newton = x - fx / dfx_
        use_bisect = (
            ~jnp.isfinite(newton)
            | (newton <= lo)
            | (newton >= hi)
            | (jnp.abs(2.0 * fx) > jnp.abs(dx_old * dfx_))
        )
        x_new = jnp.where(use_bisect, 0.5 * (lo + hi), newton)
        f_new, df_new, reached = _value_slope_reached(x_new, H, theta, params, options)
        same = jnp.sign(f_new) == jnp.sign(f_lo)
        lo2 = jnp.where(same, x_new, lo)
        f_lo2 = jnp.where(same, f_new, f_lo)
        hi2 = jnp.where(same, hi, x_new)
        step = jnp.abs(x_new - x)
        done2 = (step < xtol * (1.0 + jnp.abs(x_new))) | (f_new == 0) | (hi2 - lo2 < xtol)
        return k + 1, lo2, hi2, f_lo2, x_new, f_new, df_new, reached, step, done2

    def cond(state):
        return (state[0] < options.newton_iters) & ~state[-1]

    x0 = 0.5 * (lo + hi)
    f0, df0, reached0 = _value_slope_reached(x0, H, theta, params, options)
    same = jnp.sign(f0) == jnp.sign(f_lo)
    lo, hi, f_lo = jnp.where(same, x0, lo), jnp.where(same, hi, x0), jnp.where(same, f0, f_lo)
    init = (0, lo, hi, f_lo, x0, f0, df0, reached0, hi - lo, f0 == 0)
    k, lo, hi, f_lo, x, fx, dfx_, reached, _, done = jax.lax.while_loop(cond, body, init)
    return Root(
        x=x, value=fx, slope=dfx_, reached_bottom=reached, converged=done & jnp.isfinite(fx)
    )


@ft.partial(jax.custom_jvp, nondiff_argnums=(4,))
def implicit_root(x_star, H, theta, params, options):
    """Identity on a converged root x* of F; its derivative is the implicit function
    theorem's: dx* = -(dF/d(H, theta, params) . d(H, theta, params)) / (dF/dx).

    The gradient of F is formed explicitly (forward mode through diffrax), so the tangent is
    linear in the inputs' tangents and reverse mode (`jax.grad`) transposes it; Newton's
    iterations are never differentiated.
    """
    return x_star


@implicit_root.defjvp
def _implicit_root_jvp(options, primals, tangents):
    x_star, H, theta, params = primals
    _, dH, dtheta, dparams = tangents
    x_star = jax.lax.stop_gradient(x_star)
    grads = jax.jacfwd(
        lambda H_, th_, pa_: residual_value(x_star, H_, th_, pa_, options), argnums=(0, 1, 2)
    )(H, theta, params)
    _, slope = _value_and_slope(x_star, H, theta, params, options)
    # Where x* is not a regular root (a masked lane: jammed, failed), the tangent is zero
    # rather than inf/NaN; the coefficients are sanitised too, so that reverse mode, which
    # multiplies them by a zero cotangent, stays finite.
    ok = jnp.isfinite(slope) & (slope != 0)
    coef = jax.tree_util.tree_map(
        lambda g: jnp.where(ok & jnp.isfinite(g), -g / jnp.where(ok, slope, 1.0), 0.0), grads
    )
    dx = jax.tree_util.tree_reduce(
        jnp.add, jax.tree_util.tree_map(lambda c, d: c * d, coef, (dH, dtheta, dparams))
    )
    return x_star, dx


def scan_residual(H, theta, params, options: Options):
    """F on a log-spaced grid of top temperatures, adaptively refined.

    The F-humps that hold a pair of roots narrow as the layer thickens (about 0.08 in log tH
    at H = 100), below any affordable uniform spacing. After the uniform scan, the
    `options.refine_intervals` most suspicious intervals (a jump in F large compared with
    its smaller end value: a cliff, or a local maximum close to zero) are each refined with
    `options.refine_points` interior points, `options.refine_levels` times.

    Returns (xs, values, usable), sorted by xs; `usable` excludes failed integrations.
    """
    xs = jnp.linspace(jnp.log(options.tH_min), jnp.log(options.tH_max), options.n_scan)

    def evaluate(x):
        r = jax.vmap(lambda x_: residual(x_, H, theta, params, options))(x)
        return r.value, r.ok & jnp.isfinite(r.value)

    f, ok = evaluate(xs)
    n_new = options.refine_intervals * options.refine_points
    n_total = options.n_scan + options.refine_levels * n_new
    pad = n_total - options.n_scan
    # fixed-size buffers (padding at +inf sorts last) so that one compiled integration serves
    # every refinement level
    xs = jnp.concatenate([xs, jnp.full(pad, jnp.inf)])
    f = jnp.concatenate([f, jnp.zeros(pad)])
    ok = jnp.concatenate([ok, jnp.zeros(pad, dtype=bool)])
    frac = jnp.arange(1, options.refine_points + 1) / (options.refine_points + 1)

    def level(k, carry):
        xs, f, ok = carry
        a, b = f[:-1], f[1:]
        both = ok[:-1] & ok[1:]
        same = jnp.sign(a) == jnp.sign(b)
        score = jnp.abs(b - a) / (jnp.minimum(jnp.abs(a), jnp.abs(b)) + 1e-300)
        score = jnp.where(both & same, score, -1.0)  # sign changes are already bracketed
        _, idx = jax.lax.top_k(score, options.refine_intervals)
        new_x = (xs[idx][:, None] + frac[None, :] * (xs[idx + 1] - xs[idx])[:, None]).ravel()
        new_f, new_ok = evaluate(new_x)
        start = options.n_scan + k * n_new
        xs = jax.lax.dynamic_update_slice(xs, new_x, (start,))
        f = jax.lax.dynamic_update_slice(f, new_f, (start,))
        ok = jax.lax.dynamic_update_slice(ok, new_ok, (start,))
        order = jnp.argsort(xs)
        return xs[order], f[order], ok[order]

    xs, f, ok = jax.lax.fori_loop(0, options.refine_levels, level, (xs, f, ok))
    # the padding slots are all filled after the last level
    return xs, f, ok
