"""The stable branch followed in theta at fixed H, from the fold where it is born.

Why: a root scan of F can walk past the pair of roots that holds the stable state. Just
above theta_stop the pair is as narrow as sqrt(theta - theta_stop); in the layers that fits
of experimental data reach it sits on the edge of a cliff of F (at H = 80, (a, b, beta,
z0) = (3.075, 0.3443, 2.565, 0.116), 0.05 deg above theta_stop, F rises from -9.5 to +5.6
and falls to -1.5e4 within 1e-3 in tH, and the two roots are 2e-4 apart). No grid spacing
fixed in advance sees every such pair. The branch, however, can be followed: it is born at
the fold (x_f, theta_stop) of the threshold, and every step from there lands within a
small, predicted distance of the previous root.

`follow(x_f, theta_f, H, theta, ...)`: natural-parameter continuation by single shooting
(H <= Options.H_switch), in s = sqrt(theta - theta_f) rather than theta: near a fold the
branch is x ~ x_f + c s, smooth in s, whereas in theta its curvature diverges like
(theta - theta_f)^(-3/2) (at the example above, 0.3 deg from the fold, steps in theta of
0.02 deg already missed the root).
- First step, from the fold: the normal form F ~ F_theta s^2 + F_xx (x - x_f)^2 / 2 puts
  the upper (stable) root at x_f + c s, c = sqrt(2 F_theta / |F_xx|).
- Later steps: the tangent dx/ds = -2 s F_theta/F_x predicts the root. Newton starts above
  the prediction, at three times the error the predictor is expected to make (the last
  step's error, scaled by the square of the step ratio; at least 1e-7): the upper root of
  a birth fold has F_x < 0 until the branch's next fold, and above it F falls nearly
  linearly over a wide range, while below it F may rise through zero only within a
  narrow spike (at the example above F peaks at +10 within 1e-5 of the root while falling
  by 4e3 over 2e-3 above it). A bracket around the prediction, tried first, crawled: its
  lower end had to fall inside that spike. The step is accepted if Newton converges to a
  root with F_x < 0 within half that start distance of the prediction (within c ds on
  the first step, whose partner lies 2 c ds below the prediction).
- A step that succeeds is doubled (at most `_MAX_STEP`), one that fails is cut by 4. A
  step cut below `_MIN_STEP` ends the walk as failed: the branch folds back (the stable
  window closes) or turns too sharply to be followed.
(Hand-written loops rather than `optimistix.Newton`: its Jacobian would differentiate the
kernel in all nine inputs (`residual_of_inputs`), where one direction, x, is needed; and the
acceptance test is the branch's, not a tolerance.)
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from ._kernel import integrate
from ._options import Options
from ._shooting import N_INPUTS, THETA, X, _top, fold_jet, pack, shoot
from ._stability import leading_eigenvalue_on_cells, steady_temperature_on_cells

_FIRST_D = 0.01  # first step: the stable root this far (log tH) above the fold
_MIN_HALF_WIDTH = 1e-7  # smallest bracket half-width (log tH)
_MAX_STEP = 0.05  # in s = sqrt(theta - theta_f), radians^(1/2)
_MIN_STEP = 1e-8
_MAX_WALK = 80  # steps, accepted or cut


class _Walk(eqx.Module):
    """Loop state: the last accepted point (x, theta) of the branch and its tangent."""

    k: jax.Array  # steps tried
    s: jax.Array  # sqrt(theta - theta_f)
    x: jax.Array
    tangent: jax.Array  # dx/ds at (x, s)
    error: jax.Array  # |root - prediction| of the last accepted step
    last_step: jax.Array  # that step in s
    at_fold: jax.Array  # (x, s) is the fold itself
    step: jax.Array  # next step in s
    failed: jax.Array


class _NewtonState(eqx.Module):
    k: jax.Array
    x: jax.Array
    slope: jax.Array  # F_x at x
    done: jax.Array


def _newton(x0, H, theta, params, options: Options, iters=16):
    """Plain Newton in x from x0 (see the module docstring for the start). Returns
    (x, F_x at x, converged)."""

    def body(s: _NewtonState):
        shot = shoot(s.x, H, theta, params, options)
        x = s.x - shot.value / shot.slope
        ok = jnp.isfinite(x) & shot.ok & shot.reached_bottom
        x = jnp.where(ok, x, s.x)
        done = ok & (jnp.abs(x - s.x) < 1e-12 * (1.0 + jnp.abs(s.x)))
        return _NewtonState(jnp.where(ok, s.k + 1, iters), x, shot.slope, done)

    s = jax.lax.while_loop(
        lambda s: (s.k < iters) & ~s.done,
        body,
        _NewtonState(jnp.asarray(0), x0, jnp.asarray(jnp.nan), jnp.asarray(False)),
    )
    return s.x, s.slope, s.done


class BranchPoint(eqx.Module):
    """The stable branch at the requested angle: its root, whether the walk reached it,
    and the leading eigenvalue of the linearised dynamics there."""

    x: jax.Array  # log tH
    ok: jax.Array
    max_eigenvalue: jax.Array
    steps: jax.Array


def _value_and_gradient(x, H, theta, params, options: Options):
    """(F, F_x, F_theta) at one point, in one integration."""
    U = jnp.stack([jnp.eye(N_INPUTS)[X], jnp.eye(N_INPUTS)[THETA]])
    jet = integrate(_top(params), pack(x, H, theta, params), U, 0.0, 1.0, options, order=1)
    return jet.y[2], jet.first[0, 2], jet.first[1, 2]


def _normal_form(x_f, theta_f, H, params, options: Options):
    """(F_theta, F_xx) at the fold."""
    jet = fold_jet(x_f, H, theta_f, params, options, jnp.eye(N_INPUTS)[THETA])
    return jet.J[0, 1], jet.J[1, 0]


def follow(x_f, theta_f, H, theta, params, options: Options) -> BranchPoint:
    """The stable root at angle `theta` (radians) on the branch born at the fold
    (x_f, theta_f) of a layer of thickness H (see the module docstring). No derivatives:
    the caller applies the implicit function theorem at the answer."""
    x_f, theta_f, H, theta, params = jax.lax.stop_gradient((x_f, theta_f, H, theta, params))
    F_theta, F_xx = _normal_form(x_f, theta_f, H, params, options)
    birth = (F_theta > 0) & (F_xx < 0)
    c = jnp.sqrt(2.0 * jnp.abs(F_theta / F_xx))  # dx/ds at the fold
    s_target = jnp.sqrt(jnp.maximum(theta - theta_f, 0.0))
    first = jnp.where(jnp.isfinite(c) & (c > 0), _FIRST_D / c, 1e-3)

    def cond(w: _Walk):
        return (w.k < _MAX_WALK) & ~w.failed & (w.s < s_target)

    def body(w: _Walk):
        s_new = jnp.minimum(w.s + w.step, s_target)
        ds = s_new - w.s
        theta_new = theta_f + s_new**2
        guess = w.x + w.tangent * ds
        half = jnp.where(
            w.at_fold,
            c * ds,
            jnp.maximum(3.0 * w.error * (ds / w.last_step) ** 2, _MIN_HALF_WIDTH),
        )
        x, slope, converged = _newton(guess + half, H, theta_new, params, options)
        # the start is three predicted errors off, so the root should be within half of
        # that: a root farther away is another branch's (seen: a Newton from 3e-3 above
        # the stable root overshot it, and its partner 8e-5 below, to the upper root of
        # the next pair down, 6e-3 away)
        good = (
            converged & (slope < 0) & (jnp.abs(x - guess) < jnp.where(w.at_fold, 1.0, 0.5) * half)
        )
        _, F_x, F_t = _value_and_gradient(x, H, theta_new, params, options)
        tangent = -2.0 * s_new * F_t / F_x
        good = good & jnp.isfinite(tangent)
        step = jnp.where(good, jnp.minimum(2.0 * w.step, _MAX_STEP), 0.25 * w.step)
        return _Walk(
            k=w.k + 1,
            s=jnp.where(good, s_new, w.s),
            x=jnp.where(good, x, w.x),
            tangent=jnp.where(good, tangent, w.tangent),
            error=jnp.where(good, jnp.abs(x - guess), w.error),
            last_step=jnp.where(good, ds, w.last_step),
            at_fold=w.at_fold & ~good,
            step=step,
            failed=step < _MIN_STEP,
        )

    init = _Walk(
        k=jnp.asarray(0),
        s=jnp.asarray(0.0),
        x=x_f,
        tangent=c,
        error=jnp.asarray(0.0),
        last_step=jnp.asarray(1.0),
        at_fold=jnp.asarray(True),
        step=jnp.minimum(first, _MAX_STEP),
        failed=~birth | ~(theta > theta_f),
    )
    w = jax.lax.while_loop(cond, body, init)
    ok = ~w.failed & (w.s >= s_target) & ~w.at_fold
    t_cells = steady_temperature_on_cells(w.x, H, theta, params, options)
    lam = leading_eigenvalue_on_cells(t_cells, H, theta, params)
    return BranchPoint(x=w.x, ok=ok, max_eigenvalue=jnp.where(ok, lam, jnp.nan), steps=w.k)
