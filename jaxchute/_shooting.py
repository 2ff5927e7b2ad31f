"""Shooting from the free top: the residual F(tH), its derivatives, and its roots.

Integration runs on zeta = 1 - z/H in [0, 1] (top to bottom), so H enters only as an input
of the integration and never changes a shape: a new (H, theta) never recompiles.

F(tH) is the scaled bottom heat flux q(0)/sqrt(tH) of the trajectory started at the top with
t(H) = tH, q(H) = 0, p(H) = p0. Where the trajectory reaches t = 0 inside the layer, the
integration stops at the end of that step and F is the flux there. That flux is strictly
positive (w = sqrt t can only decrease towards the bottom with q > 0), so F keeps its sign
across those top temperatures and has no spurious roots there.

Every integration goes through the one kernel of `_kernel`, with its inputs packed into one
vector (`pack`): log tH, H, theta (radians), then the numeric `Params` leaves. Derivatives
are the kernel's variational equations, never autodiff through diffrax.
"""

import dataclasses
import functools as ft
from collections.abc import Callable

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ._implicit import implicit_solution
from ._kernel import integrate, sample, sample_jet
from ._model import top_pressure
from ._options import Options
from ._params import Params

PARAMETER_INPUTS = ("a", "b", "beta", "alpha0", "z0", "k")
N_INPUTS = 3 + len(PARAMETER_INPUTS)  # log tH, H, theta, then the parameters
X, H_IN, THETA = 0, 1, 2  # positions in the packed inputs


def pack(x, H, theta, params: Params):
    """The kernel's input vector (log tH, H, theta, a, b, beta, alpha0, z0, k)."""
    leaves = [x, H, theta] + [getattr(params, n) for n in PARAMETER_INPUTS]
    return jnp.stack([jnp.asarray(v, dtype=float) for v in leaves])


def params_of(v, momentum: str) -> Params:
    return Params(**{n: v[i] for i, n in enumerate(PARAMETER_INPUTS)}, momentum=momentum)


class TopProblem(eqx.Module):
    """Inputs -> (start state, integration arguments) for shooting from the free top."""

    momentum: str = eqx.field(static=True)
    velocity: bool = eqx.field(static=True, default=False)

    def __call__(self, pi):
        x, H, theta = pi[X], pi[H_IN], pi[THETA]
        params = params_of(pi[3:], self.momentum)
        y0 = [top_pressure(theta, params), jnp.ones_like(x), jnp.zeros_like(x)]
        if self.velocity:
            y0.append(jnp.zeros_like(x))
        return jnp.stack(y0), (H, theta, params, jnp.exp(0.5 * x))


def _top(params, velocity=False):
    return TopProblem(momentum=params.momentum, velocity=velocity)


def zero_if_nonfinite(a):
    """Zero where not finite: a masked lane's derivatives must not poison a batch (reverse
    mode multiplies them by zero cotangents)."""
    return jnp.where(jnp.isfinite(a), a, 0.0)


class Shot(eqx.Module):
    """F and dF/dlog tH at one trial top temperature."""

    value: Float[Array, ""]  # q(end)/sqrt(tH)
    slope: Float[Array, ""]  # dF/dx, x = log tH
    reached_bottom: Bool[Array, ""]  # False where t = 0 was reached inside the layer
    ok: Bool[Array, ""]  # the integration succeeded (steps not exhausted)


def _integration_ok(result):
    return (result == dfx.RESULTS.successful) | (result == dfx.RESULTS.event_occurred)


def shoot(x, H, theta, params: Params, options: Options, slope: bool = True) -> Shot:
    """The shooting residual and (if `slope`, static) its slope at log top temperature x
    (theta in radians). Without the slope the integration is half as costly."""
    order = 1 if slope else 0
    U = jnp.eye(N_INPUTS)[X : X + 1] if slope else None
    jet = integrate(_top(params), pack(x, H, theta, params), U, 0.0, 1.0, options, order=order)
    return Shot(
        value=jet.y[2],
        slope=jet.first[0, 2] if slope else jnp.full_like(jet.y[2], jnp.nan),
        reached_bottom=jet.reached,
        ok=_integration_ok(jet.result),
    )


def trajectory(
    x, H, theta, params, options: Options, ts, *, velocity=False, adjoint=None, variational=False
):
    """The scaled state (p, w/sqrt(tH), q/sqrt(tH)[, v(H) - v]) at the points `ts` of zeta
    from the top with log t(H) = x; shape (len(ts), 3 or 4). Differentiable through
    diffrax by `adjoint`, or with `variational` (static) by the kernel's first variational
    equation in every input direction (`_sampled`)."""
    ts = jnp.asarray(ts, dtype=float)
    pi = pack(x, H, theta, params)
    if variational:
        return _sampled(_top(params, velocity), pi, options, ts, velocity)
    return sample(_top(params, velocity), pi, options, ts, velocity=velocity, adjoint=adjoint)


@ft.partial(jax.custom_jvp, nondiff_argnums=(0, 2, 4))
def _sampled(problem, pi, options: Options, ts, velocity: bool):
    """The trajectory at `ts` from the packed inputs; its derivative (any mode, order one)
    is the kernel's first variational equation, sampled from the same dense output: the
    augmented vector field is traced, not a transformation of diffrax's whole loop (the
    tangent program of `solve`: 0.1-0.5 s less tracing, the same compilation)."""
    return sample(problem, pi, options, ts, velocity=velocity)


@_sampled.defjvp
def _sampled_jvp(problem, options, velocity, primals, tangents):
    (pi, ts), (dpi, _) = primals, tangents
    jet = sample_jet(problem, pi, jnp.eye(N_INPUTS), options, ts, velocity=velocity)
    return jet.y, jnp.einsum("skn,k->sn", zero_if_nonfinite(jet.first), dpi)


# --- F and (F, dF/dx) as functions of the inputs, with the kernel's derivatives ------------


@ft.partial(jax.custom_jvp, nondiff_argnums=(1, 2))
def residual_of_inputs(pi, momentum: str, options: Options):
    """F at the packed inputs; its derivative (any mode, any order one) is the kernel's
    first variational equation in every input direction."""
    jet = integrate(TopProblem(momentum), pi, None, 0.0, 1.0, options, order=0)
    return jet.y[2]


@residual_of_inputs.defjvp
def _residual_jvp(momentum, options, primals, tangents):
    (pi,), (dpi,) = primals, tangents
    jet = integrate(TopProblem(momentum), pi, jnp.eye(N_INPUTS), 0.0, 1.0, options, order=1)
    return jet.y[2], zero_if_nonfinite(jet.first[:, 2]) @ dpi


@ft.partial(jax.custom_jvp, nondiff_argnums=(1, 2))
def fold_residual_of_inputs(pi, momentum: str, options: Options):
    """(F, dF/dx) at the packed inputs: zero at a fold. Its derivative is the kernel's second
    variational equation (mixed derivatives with x)."""
    U = jnp.eye(N_INPUTS)[X : X + 1]
    jet = integrate(TopProblem(momentum), pi, U, 0.0, 1.0, options, order=1)
    return jnp.stack([jet.y[2], jet.first[0, 2]])


@fold_residual_of_inputs.defjvp
def _fold_residual_jvp(momentum, options, primals, tangents):
    (pi,), (dpi,) = primals, tangents
    jet = integrate(TopProblem(momentum), pi, jnp.eye(N_INPUTS), 0.0, 1.0, options, order=2)
    value = jnp.stack([jet.y[2], jet.first[X, 2]])
    tangent = jnp.stack(
        [zero_if_nonfinite(jet.first[:, 2]) @ dpi, zero_if_nonfinite(jet.second[:, 2]) @ dpi]
    )
    return value, tangent


class FoldJet(eqx.Module):
    """The fold system G = (F, dF/dx) at (x, y) and its Jacobian in (x, y...)."""

    G: Float[Array, " 2"]
    J: Float[Array, "2 k"]  # columns: d/dx, then one per direction
    ok: Bool[Array, ""]  # the trajectory reached the bottom


def fold_jacobian(x, H, theta, params, options: Options, directions) -> FoldJet:
    """G and its derivatives along x and along each row of `directions` (d(inputs)/dy per
    unknown y), in one integration: J = [[F_x, F_y...], [F_xx, F_xy...]]."""
    U = jnp.concatenate([jnp.eye(N_INPUTS)[X][None], directions], axis=0)
    jet = integrate(_top(params), pack(x, H, theta, params), U, 0.0, 1.0, options, order=2)
    return FoldJet(
        G=jnp.stack([jet.y[2], jet.first[0, 2]]),
        J=jnp.stack([jet.first[:, 2], jet.second[:, 2]]),
        ok=jet.reached,
    )


def fold_jet(x, H, theta, params, options: Options, y_direction) -> FoldJet:
    """G and dG/d(x, y) in one integration; `y_direction` is d(inputs)/dy (e.g. H e_H for
    y = log H, e_theta for y = theta)."""
    return fold_jacobian(x, H, theta, params, options, y_direction[None])


# --- roots ----------------------------------------------------------------------------


class Root(eqx.Module):
    x: Float[Array, ""]  # log tH
    value: Float[Array, ""]  # F at x
    slope: Float[Array, ""]  # dF/dx at x: its size measures the conditioning of the root
    reached_bottom: Bool[Array, ""]  # the trajectory from x reaches z = 0 with t > 0
    converged: Bool[Array, ""]


class _NewtonState(eqx.Module):
    """Safeguarded Newton on one bracket; `x` is the point to evaluate next."""

    k: Array
    lo: Array
    hi: Array
    f_lo: Array  # F at lo (its sign decides which end a new point replaces)
    x: Array
    shot: Shot  # at the previously evaluated point
    x_eval: Array  # that point
    step_old: Array
    done: Array


class ShotIteration(eqx.Module):
    """A one-dimensional iteration that evaluates one shot per pass (`iterate`): its loop
    `state` (a module with the pass count `k`, the point `x` to evaluate next and `done`)
    and `update(state, shot)`, its next state (static)."""

    state: eqx.Module
    update: Callable = eqx.field(static=True)


def iterate(iterations, which, H, theta, params, options: Options):
    """The iteration `iterations[which]` (`which` traced) run until done or
    `options.newton_iters` passes, in one loop whichever it is, with one call of `shoot`.
    XLA compiles a function once per call site, and the integration is the largest part of
    such a loop: a search that runs Newton on a root at one step and the hump top's
    regula falsi at another (`_folds._top_pair`) compiled the kernel twice. Returns every
    iteration's state, the others' as they started."""
    which = jnp.asarray(which)

    def chosen(values):
        return jnp.stack([jnp.asarray(v) for v in values])[which]

    def cond(states):
        k, done = chosen([s.k for s in states]), chosen([s.done for s in states])
        return (k < options.newton_iters) & ~done

    def body(states):
        # Under `vmap` the body runs on every lane while any goes on, and a finished lane's
        # new state is dropped: its shot is of NaN, which the kernel integrates over no
        # interval (a finished Newton lane beside one still iterating cost a whole shot).
        x = jnp.where(cond(states), chosen([s.x for s in states]), jnp.nan)
        shot = shoot(x, H, theta, params, options)
        return tuple(
            jax.tree_util.tree_map(
                lambda n, o, i=i: jnp.where(which == i, n, o), it.update(s, shot), s
            )
            for i, (it, s) in enumerate(zip(iterations, states))
        )

    return jax.lax.while_loop(cond, body, tuple(it.state for it in iterations))


def _newton_update(s: _NewtonState, shot: Shot, xtol) -> _NewtonState:
    same = jnp.sign(shot.value) == jnp.sign(s.f_lo)
    lo = jnp.where(same, s.x, s.lo)
    hi = jnp.where(same, s.hi, s.x)
    f_lo = jnp.where(same, shot.value, s.f_lo)
    newton = s.x - shot.value / shot.slope
    bisect = (
        ~jnp.isfinite(newton)
        | (newton <= lo)
        | (newton >= hi)
        | (jnp.abs(2.0 * shot.value) > jnp.abs(s.step_old * shot.slope))
    )
    x_next = jnp.where(bisect, 0.5 * (lo + hi), newton)
    step = jnp.abs(x_next - s.x)
    done = (step < xtol * (1.0 + jnp.abs(s.x))) | (shot.value == 0) | (hi - lo < xtol)
    return _NewtonState(s.k + 1, lo, hi, f_lo, x_next, shot, s.x, step, done)


def newton_iteration(lo, hi, f_lo, f_hi, xtol=1e-12, active=True) -> ShotIteration:
    """`bracketed_newton`'s iteration, for `iterate` (`newton_root` reads its answer)."""
    lo, hi = jax.lax.stop_gradient((lo, hi))
    nan = jnp.asarray(jnp.nan)
    blank = Shot(nan, nan, jnp.asarray(False), jnp.asarray(False))
    done = ~jnp.asarray(active)
    init = _NewtonState(
        jnp.asarray(0), lo, hi, f_lo, _chord_start(lo, hi, f_lo, f_hi), blank, nan, hi - lo,
        done,
    )  # fmt: skip
    return ShotIteration(init, ft.partial(_newton_update, xtol=xtol))


def newton_root(s: _NewtonState, xtol=1e-12) -> Root:
    return Root(
        x=s.x_eval,
        value=s.shot.value,
        slope=s.shot.slope,
        reached_bottom=s.shot.reached_bottom,
        converged=s.done & _is_root(s.shot, s.x_eval, xtol),
    )


def bracketed_newton(
    lo, hi, f_lo, f_hi, H, theta, params, options: Options, xtol=1e-12, active=True
) -> Root:
    """Newton's method on log tH safeguarded by the bracket [lo, hi] (F changes sign on it).

    It starts where the chord through the scan's (lo, f_lo) and (hi, f_hi) crosses zero
    (kept at least 1/16 of the bracket from either end; the midpoint where the chord is not
    finite): a scan interval is 0.2 wide in log tH, and from its midpoint Newton needs
    more iterations (one Newton solve at (10, 25 deg): 1.3 -> 1.0 ms from the chord).

    A Newton step that would leave the bracket, or that does not shrink the step fast enough,
    is replaced by bisection (`rtsafe`), so every trial point stays inside the physical domain
    and inside the bracket. Newton's derivative is the kernel's variational equation.
    (A hand-written loop rather than `optimistix.Newton`: the bracket, which keeps trial
    points away from the t = 0 region and from neighbouring roots, has no optimistix
    counterpart; `optimistix.Bisection` alone converges linearly.)
    Where not `active` nothing is evaluated (`converged` False): under `vmap`, a padding
    lane would otherwise iterate on a bracket without a root, and every lane with it.
    """
    (s,) = iterate((newton_iteration(lo, hi, f_lo, f_hi, xtol, active),), 0, H, theta,
                   params, options)  # fmt: skip
    return newton_root(s, xtol)


def _chord_start(lo, hi, f_lo, f_hi):
    chord = lo - f_lo * (hi - lo) / (f_hi - f_lo)
    margin = (hi - lo) / 16.0
    return jnp.where(
        jnp.isfinite(chord), jnp.clip(chord, lo + margin, hi - margin), 0.5 * (lo + hi)
    )


def _is_root(shot: Shot, x, xtol):
    """Whether the last point evaluated is a root: its Newton correction F / F' is within
    a few `xtol`. A bracket that collapsed without one (`f_lo` of the wrong sign: the scan
    integrates at the looser `scan_rtol`, so a root within its error of a scan point can
    shift a sign change by one interval; or a jump of F across zero) is no root: its
    `converged` is False, never a good status."""
    correction = jnp.abs(shot.value / shot.slope)
    return jnp.isfinite(shot.value) & (correction <= 10.0 * xtol * (1.0 + jnp.abs(x)))


class ResidualScan(eqx.Module):
    """F on a sorted grid of log top temperatures."""

    x: Float[Array, " n"]
    value: Float[Array, " n"]
    usable: Bool[Array, " n"]  # the integration succeeded and F is finite

    def all_usable(self):
        """Whether every point evaluated is usable (the slots of a level that did not run,
        at x = +inf, are not points)."""
        return jnp.all(self.usable | jnp.isposinf(self.x))


def _scan_options(options: Options) -> Options:
    """The options of the scan's integrations: the looser of the scan's and the solver's
    tolerances (a scan more accurate than the roots would buy nothing)."""
    return dataclasses.replace(
        options,
        rtol=max(options.rtol, options.scan_rtol),
        atol=max(options.atol, options.scan_atol),
    )


_CLIFF = 2.0  # a sign change more than this many times steeper than both neighbours is refined


def _suspicion(xs, f, ok, count_linear_jumps=True):
    """How likely each interval of the scan (both ends of one sign) is to hide a pair of
    roots: the largest of
    - the jump of F across it over its smaller end value (a cliff, or a hump close to zero);
    - how far the trend of the interval to its left, continued across it, would carry F
      past zero, relative to |F| at its left end (and the same from the right). This finds
      the pairs that hide between two refined neighbours: a narrow hump (or dip) whose
      flanks the neighbours see rising towards zero while both ends of the interval lie
      well away from it.
    An interval with a sign change (already bracketed) scores only when a neighbour's trend
    heads away from zero at its end (by how far), or, below 1, when it is more than
    `_CLIFF` times steeper than both neighbours; one with an unusable end, -1. Without
    `count_linear_jumps` (static), a jump across an interval whose slope is within a factor
    `_CLIFF` of both neighbours' does not count: F is locally linear there, and its end
    lies near zero only because a simple root lies just beyond it."""
    a, b = f[:-1], f[1:]
    both = ok[:-1] & ok[1:]
    same = jnp.sign(a) == jnp.sign(b)
    jump = jnp.abs(b - a) / (jnp.minimum(jnp.abs(a), jnp.abs(b)) + 1e-300)
    width = jnp.where(both, xs[1:] - xs[:-1], 1.0)
    slope = jnp.where(both, (b - a) / width, 0.0)
    zero = jnp.zeros(1)
    from_left = jnp.concatenate([zero, slope[:-1]])  # the left neighbour's trend at x_i
    from_right = jnp.concatenate([slope[1:], zero])  # the right neighbour's, at x_{i+1}
    past_zero_left = -jnp.sign(a) * from_left * width / (jnp.abs(a) + 1e-300)
    past_zero_right = jnp.sign(b) * from_right * width / (jnp.abs(b) + 1e-300)
    if not count_linear_jumps:
        jump = jnp.where(_locally_linear(slope, from_left, from_right), 0.0, jump)
    score = jnp.maximum(jump, jnp.maximum(past_zero_left, past_zero_right))
    # A sign change against a neighbour's trend (F heading away from zero at that end, yet
    # crossing it inside) hides an extremum, and may hide a pair besides the root that the
    # bracket already holds.
    turn = jnp.maximum(-past_zero_left, -past_zero_right)
    against = turn > 0
    # A sign change much steeper than both neighbours (a cliff) may hide a pair beside its
    # root: F from +3.9 to -346 across one interval whose neighbours fall by 73 and 390
    # per unit log tH held three roots (1.271, 1.403, 1.503) at a random parameter set.
    # Across a simple root F's slope changes monotonically, so it is not steeper than both.
    flank = jnp.maximum(jnp.abs(from_left), jnp.abs(from_right))
    steep = jnp.where(flank > 0, jnp.abs(slope) / (flank + 1e-300), 0.0)
    # ranked below every hump that a neighbour's trend carries past zero (scores above 1):
    # sign changes are steep at the kinks of F where trajectories start reaching t = 0
    cliff = jnp.where(steep > _CLIFF, 1.0 - 1.0 / steep, -1.0)
    crossing = jnp.maximum(jnp.where(against, turn, -1.0), cliff)
    return jnp.where(both, jnp.where(same, score, crossing), -1.0)


def _locally_linear(slope, from_left, from_right):
    """Whether an interval's slope is within a factor `_CLIFF` of both neighbours' (same
    sign): no cliff, no turn."""

    def close(other):
        ratio = slope / jnp.where(other == 0, jnp.inf, other)
        return (ratio > 1.0 / _CLIFF) & (ratio < _CLIFF)

    return close(from_left) & close(from_right)


def scan_residual(H, theta, params, options: Options) -> ResidualScan:
    """F on a log-spaced grid of top temperatures, adaptively refined.

    The F-humps that hold a pair of roots narrow as the layer thickens (about 0.08 in log tH
    at H = 100), below any affordable uniform spacing. After the uniform scan, the
    `options.refine_intervals` most suspicious intervals (`_suspicion`: a cliff, a hump
    close to zero, or a neighbour's trend that would cross zero inside) are each refined
    with `options.refine_points` interior points, `options.refine_levels` times. Then,
    up to `options.refine_top_levels` times and only while it is still suspicious
    (`_top_suspicious`), the top of the root range is refined once more: the stable state
    is the upper root of the top pair, and at the parameters that fits of experimental
    data reach it sits on the face of a cliff of F (a fall by 1e3 within 1e-3 in tH) among
    pairs 1e-4 to 1e-3 wide. At the fit of forterre_pouliquen_2003, 74 angles at H = 40,
    two levels missed it at 13 angles, these levels at 1. (Ranking the top cliff first
    within the two levels did as well there, but displaced the refinement that finds a
    pair at 0.132 beside a root at 0.129: `test_hard_cases`.) The slots of a level not run
    hold x = +inf and are not points (`ResidualScan.all_usable`).

    Every evaluation goes through one vmapped batch of `refine_intervals * refine_points`
    trial points (one compiled integration for the whole scan): the uniform grid is
    `options.n_scan` points rounded up to a whole number of such batches. The scan
    integrates at `options.scan_rtol` (`_scan_options`): it needs signs and trends, and
    `bracketed_newton` refines each bracket at full accuracy and reports a root only where
    its own Newton correction vanishes.
    """
    coarse = _scan_options(options)
    batch = options.refine_intervals * options.refine_points
    n_blocks = -(-options.n_scan // batch)
    n_grid = n_blocks * batch
    grid = jnp.linspace(jnp.log(options.tH_min), jnp.log(options.tH_max), n_grid)
    frac = jnp.arange(1, options.refine_points + 1) / (options.refine_points + 1)

    def most_suspicious(xs, f, ok):
        return jax.lax.top_k(_suspicion(xs, f, ok), options.refine_intervals)[1]

    def top_of_range(xs, f, ok):  # (int32, as top_k's indices)
        return _top_window(xs, f, ok, options.refine_intervals).astype(jnp.int32)

    def level(k, scan: ResidualScan):
        uniform = jax.lax.dynamic_slice(grid, (jnp.minimum(k, n_blocks - 1) * batch,), (batch,))
        regular = k < n_blocks + options.refine_levels
        idx = jax.lax.cond(regular, most_suspicious, top_of_range, *_scan_arrays(scan))
        x = scan.x  # the interior points of the intervals idx
        refine = (x[idx][:, None] + frac[None, :] * (x[idx + 1] - x[idx])[:, None]).ravel()
        new_x = jnp.where(k < n_blocks, uniform, refine)
        s = jax.vmap(lambda x_: shoot(x_, H, theta, params, coarse, slope=False))(new_x)
        # fixed-size buffers: unfilled slots hold +inf and sort last
        xs = jax.lax.dynamic_update_slice(scan.x, new_x, (k * batch,))
        f = jax.lax.dynamic_update_slice(scan.value, s.value, (k * batch,))
        ok = jax.lax.dynamic_update_slice(scan.usable, s.ok & jnp.isfinite(s.value), (k * batch,))
        order = jnp.argsort(xs)
        return ResidualScan(x=xs[order], value=f[order], usable=ok[order])

    n_levels = n_blocks + options.refine_levels

    def more(c: _Levels):  # every regular level, then the top while it is still suspicious
        top = _top_suspicious(c.scan, options.refine_intervals)
        return (c.k < n_levels) | ((c.k < n_levels + options.refine_top_levels) & top)

    def once_more(c: _Levels):
        return _Levels(c.k + 1, level(c.k, c.scan))

    # (one loop, one call of `level`: the batch of shots is compiled once)
    return jax.lax.while_loop(more, once_more, _Levels(jnp.asarray(0), empty_scan(options))).scan


class _Levels(eqx.Module):
    """Loop state of the scan's levels: the uniform blocks, the regular refinements, then
    the further refinements at the top of the root range."""

    k: Array  # the next level
    scan: ResidualScan


def _scan_arrays(scan: ResidualScan):
    return scan.x, scan.value, scan.usable


def _top_sign_change(f, ok):
    """Index of the largest interval of the scan across which F changes sign (-1: none)."""
    change = ok[:-1] & ok[1:] & (jnp.sign(f[:-1]) != jnp.sign(f[1:]))
    return jnp.max(jnp.where(change, jnp.arange(change.shape[0]), -1))


def _top_window(xs, f, ok, k):
    """The `k` intervals from the one below the largest sign change up (clipped to the
    evaluated points)."""
    last = jnp.sum(jnp.isfinite(xs)) - 2  # the last interval with both ends evaluated
    start = jnp.clip(_top_sign_change(f, ok) - 1, 0, jnp.maximum(last - k + 1, 0))
    return jnp.clip(start + jnp.arange(k), 0, last)


def _top_suspicious(scan: ResidualScan, k: int):
    """Whether the top of the root range (`_top_window`) still holds an interval that
    `_suspicion` scores above 1 (a hump carried past zero, a jump where F is not locally
    linear), or whether the largest sign change itself scores (a cliff, or a turn against a
    neighbour's trend). A jump where F is linear is a scan point that landed next to a
    simple root: near a jamming threshold, 0.02 deg above it at H = 10, refinement after
    refinement only zoomed in on the stable root (F 2e-4, 2e-5, 1e-6 at the point below)."""
    xs, f, ok = _scan_arrays(scan)
    top = _top_sign_change(f, ok)
    score = _suspicion(xs, f, ok, count_linear_jumps=False)
    window = score[_top_window(xs, f, ok, k)]
    return (top >= 0) & (jnp.any(window > 1.0) | (score[jnp.maximum(top, 0)] > 0.0))


def empty_scan(options: Options) -> ResidualScan:
    """A scan of `scan_residual`'s size with nothing evaluated (every point unusable; the
    unfilled slots hold +inf and sort last)."""
    batch = options.refine_intervals * options.refine_points
    levels = options.refine_levels + options.refine_top_levels
    n_total = -(-options.n_scan // batch) * batch + levels * batch
    return ResidualScan(
        x=jnp.full(n_total, jnp.inf),
        value=jnp.zeros(n_total),
        usable=jnp.zeros(n_total, dtype=bool),
    )


# --- derivatives of a root --------------------------------------------------------------


class RootResidual(eqx.Module):
    """F(x; H, theta, params) as the residual of the implicit function theorem."""

    options: Options = eqx.field(static=True)

    def __call__(self, x, args):
        H, theta, params = args
        return residual_of_inputs(pack(x, H, theta, params), params.momentum, self.options)


def implicit_root(x_star, H, theta, params, options: Options, ok=True):
    """Identity on a converged root x* of F; its derivatives w.r.t. H, theta and the
    parameters are the implicit function theorem's (zero where `ok` is False)."""
    return implicit_solution(x_star, ok, RootResidual(options), (H, theta, params))
