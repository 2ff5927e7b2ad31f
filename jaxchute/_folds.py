r"""The jamming threshold: folds of the stable branch of flowing states.

At $H = H_{stop}(\theta)$ the stable flowing state is born with its unstable partner at a
fold of the shooting residual: $F = 0$ and $\partial F/\partial x = 0$ together ($x = \log t_H$).
The 2x2 fold system is solved by damped Newton with the Jacobian from the kernel's second
variational equations, in unknowns $(x, \log H)$ at fixed theta (`h_stop`) or
$(x, \theta)$ at fixed H (`theta_stop`).

The system has other solutions: folds of the small-$t_H$ branches, at other H. The initial
guess therefore comes from an ascending sweep over H (or theta): at each grid value the
largest root is refined and its linear stability computed; the first grid value with a
stable state brackets the fold, bisection on the sign of F at the top of that stable
pair's hump narrows the bracket, and Newton starts from the top of the hump at its upper
end. A fold is accepted only where no stable state exists just below it (a stable pair that
shares its run of F with a smaller pair can lead Newton to the smaller pair's fold); else
the search brackets again below it.
Gradients come from the implicit function theorem on the fold system.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._brackets import HumpTop, hump_answer, hump_iteration
from ._bulk import theta_inf_rad
from ._implicit import implicit_solution
from ._newton import Step, newton
from ._results import RESULTS
from ._shooting import (
    H_IN,
    N_INPUTS,
    THETA,
    FoldJet,
    empty_scan,
    fold_jet,
    fold_residual_of_inputs,
    iterate,
    newton_iteration,
    newton_root,
    pack,
    scan_residual,
    shoot,
)
from ._stability import leading_eigenvalue


def _split(u, fixed, mode):
    """(x, H, theta) from the unknowns u = (x, y) and the fixed variable."""
    if mode == "H":  # unknowns (x, log H), theta fixed
        return u[0], jnp.exp(u[1]), fixed
    return u[0], fixed, u[1]  # unknowns (x, theta), H fixed


def _y_direction(u, mode):
    """d(kernel inputs)/dy for the second unknown y."""
    if mode == "H":
        return jnp.exp(u[1]) * jnp.eye(N_INPUTS)[H_IN]
    return jnp.eye(N_INPUTS)[THETA]


def fold_system(u, fixed, params, options, mode) -> FoldJet:
    """G = (F, dF/dx) at u = (x, y) and its Jacobian, from one integration."""
    x, H, theta = _split(u, fixed, mode)
    return fold_jet(x, H, theta, params, options, _y_direction(u, mode))


def _fold_newton(u0, fixed, params, options, mode):
    """Newton on the fold system from u0, steps capped at one e-fold in tH and in H (or 2
    degrees in theta): the cap keeps the iteration on the stable branch's fold instead of
    jumping to a small-tH one. Returns (u, converged, J), J the Jacobian at the last
    iterate."""
    cap = jnp.array([1.0, 1.0 if mode == "H" else 0.035])

    def linearise(u):
        jet = fold_system(u, fixed, params, options, mode)
        return jet.G, jet.J, jnp.asarray(True), (jet.J, jet.G)

    def capped(u, d, G, state):
        scale = 1.0 / jnp.maximum(1.0, jnp.max(jnp.abs(d) / cap))
        size = jnp.max(jnp.abs(scale * d))
        return Step(scale=scale, size=size, converged=size < 1e-11, reject=jnp.asarray(False))

    last0 = (jnp.eye(2), jnp.full(2, jnp.inf))
    s = newton(linearise, capped, u0, options.fold_iters, last0)
    J, G = s.last
    converged = s.converged & jnp.all(jnp.isfinite(s.u)) & (jnp.linalg.norm(G) < 1e-7)
    return s.u, converged, J


# A threshold whose estimated error (`fold_error`) exceeds this, relative (or 10 rtol, where
# the tolerances asked for are looser), is reported `ill_conditioned` with its value: the
# accuracy of H_stop and theta_stop that docs/numerics.md documents (a thick layer's
# H_stop, `_threshold._thick_h_stop`, is checked against it too)
THRESHOLD_RTOL = 1e-9


# The finest tolerance `fold_error` integrates at: below it float64's rounding takes over
# and the steps multiply, so tolerances tighter than 10 x this are estimated from above.
_FINEST_RTOL = 1e-13
# `fold_determined` asks the estimate to be within half the bound: at 19 folds it was 0.8
# to 1.25 times the error measured (`fold_error`)
_SAFETY = 2.0


def fold_error(u, J, fixed, params, options, mode):
    """The estimated relative error of the fold u = (x, y)'s threshold (H_stop for y = log H,
    theta_stop for y = theta), G's Jacobian J there.

    To first order an error dF of the integrated F moves the fold's y by dF / F_y (F_x = 0
    there): the threshold is ill-conditioned where F barely changes with y, as near a
    turning point of the fold curve. dF is F at the fold integrated once more at a tenth of
    the tolerances (F = 0 there at the tolerances themselves): the error of F itself, to
    the tighter integration's own error. At 19 folds (the paper's parameters, both fitted
    sets and random draws of the fits' region; theta_stop at H = 2 to 40, h_stop at 22 to
    80 deg and at a thin steep layer) the estimate was 0.81 to 1.24 (typically 0.9) times
    the error measured against the same search at rtol 1e-13
    (`benchmarks/fold_conditioning.py`). An estimate from 10 times looser tolerances, used
    before, was 1.2 to 13 times the error, and flagged a fold whose error was 1.3e-10;
    it is still the estimate for tolerances tighter than 1e-12, where a tenth of them would
    pass float64's rounding."""
    x, H, theta = _split(u, fixed, mode)
    factor = 0.1 if options.rtol * 0.1 >= _FINEST_RTOL else 10.0
    other = dataclasses.replace(options, rtol=factor * options.rtol, atol=factor * options.atol)
    F = shoot(x, H, theta, params, other, slope=False).value
    dy = jnp.abs(jnp.where(jnp.isfinite(F), F, jnp.inf)) / jnp.abs(J[0, 1])
    return dy if mode == "H" else dy / jnp.abs(u[1])


def fold_determined(u, J, fixed, params, options, mode, ok):
    """Whether the fold u's threshold is determined to `THRESHOLD_RTOL` (or 10 rtol) by
    `fold_error`, with a margin of `_SAFETY` (True where not `ok`: nothing is integrated
    there)."""
    bound = max(THRESHOLD_RTOL, 10.0 * options.rtol) / _SAFETY
    return jax.lax.cond(
        ok,
        lambda: fold_error(u, J, fixed, params, options, mode) <= bound,
        lambda: jnp.asarray(True),
    )


class FoldResidual(eqx.Module):
    """The fold system as a function of the unknowns, for the implicit function theorem."""

    options: object = eqx.field(static=True)
    mode: str = eqx.field(static=True)

    def __call__(self, u, args):
        fixed, params = args
        x, H, theta = _split(u, fixed, self.mode)
        pi = pack(x, H, theta, params)
        return fold_residual_of_inputs(pi, params.momentum, self.options)


def implicit_fold(u_star, fixed, params, options, mode, ok=True):
    """Identity on a solution u* of the fold system; its derivatives w.r.t. the fixed
    variable and the parameters are the implicit function theorem's (zero where `ok` is
    False)."""
    return implicit_solution(u_star, ok, FoldResidual(options, mode), (fixed, params))


class _PairTest(eqx.Module):
    """`_top_pair`'s answer: whether the largest root is stable, the top of its hump and
    the hump's extent; with `hump`, the top of the known hump instead (`top`)."""

    stable: jax.Array
    x_top: jax.Array
    x_run: jax.Array
    top: HumpTop


def _top_pair(H, theta, params, options, known=None, hump=False) -> _PairTest:
    """On a coarse x scan: whether the largest root is stable, the top of its hump, and the
    hump's extent (the scan points just outside its positive run of F, around both roots
    of the pair). With `known` = (lo, hi, use): where `use`, the root refined is instead the
    one in [lo, hi] (F > 0 at lo, < 0 at hi, in about the ratio 1 : -4: a pair's upper
    root). Where `hump` (traced; with `use`), [lo, hi] is a hump's extent and only its top
    is found (`_brackets.hump_iteration`'s regula falsi, the bisections' test): no root, no
    spectrum. The root's Newton and the hump's regula falsi are one loop with one call of
    the kernel (`_shooting.iterate`), so a search compiles the order-one shot once."""
    use = jnp.asarray(False) if known is None else known[2]
    scan = jax.lax.cond(  # (no scan where the root's bracket is known)
        use,
        lambda: empty_scan(options),
        lambda: scan_residual(H, theta, params, options),
    )
    xs, f = scan.x, jnp.where(scan.usable, scan.value, -jnp.inf)
    # + to -: the upper root of a pair (not at the unfilled slots, x = +inf)
    down = (f[:-1] > 0) & (f[1:] <= 0) & jnp.isfinite(xs[1:])
    idx = jnp.arange(xs.shape[0] - 1)
    i = jnp.max(jnp.where(down, idx, -1))
    has = i >= 0
    i = jnp.maximum(i, 0)
    lo, hi, f_lo, f_hi = xs[i], xs[i + 1], f[i], f[i + 1]
    if known is not None:
        lo, hi = jnp.where(use, known[0], lo), jnp.where(use, known[1], hi)
        f_lo, f_hi, has = jnp.where(use, 1.0, f_lo), jnp.where(use, -4.0, f_hi), has | use
    hump = jnp.asarray(hump)
    newton, falsi = iterate(
        (
            newton_iteration(lo, hi, f_lo, f_hi, active=has & ~hump),
            hump_iteration(lo, hi, active=hump),
        ),
        hump.astype(int), H, theta, params, options,
    )  # fmt: skip
    root = newton_root(newton)
    lam = jax.lax.cond(
        has & root.converged & ~hump,
        lambda: leading_eigenvalue(root.x, H, theta, params, options, sign_only=True),
        lambda: jnp.asarray(jnp.inf),
    )
    stable = has & root.converged & (lam < 0)
    # the positive run of F ending at i: its maximum is near the fold of this pair
    j = jnp.arange(xs.shape[0])
    last_neg = jnp.max(jnp.where((j <= i) & (f <= 0), j, -1))
    in_run = (j > last_neg) & (j <= i)
    x_top = xs[jnp.argmax(jnp.where(in_run, f, -jnp.inf))]
    x_run = jnp.stack([xs[jnp.maximum(last_neg, 0)], xs[i + 1]])
    return _PairTest(stable, x_top, x_run, hump_answer(falsi))


class _Bisection(eqx.Module):
    """The bracket of the fold and its bisections so far (`_halved`)."""

    n: jax.Array
    y_lo: jax.Array
    y_hi: jax.Array
    x_hi: jax.Array  # top of the tracked pair's hump at y_hi
    stop: jax.Array  # the hump's top could not be found: the bracket stays as it is


def _grid(fixed, params, options, mode, H_last):
    """The ascending grid of y (log H, or theta) and the number of its values swept."""
    n = n_sweep = options.fold_grid
    if mode == "H":
        # single shooting up to twice fold_H_switch: a fold at exactly fold_H_switch must
        # still be bracketed, and `fold_curve`'s fallback keeps single shooting's answers
        # up to there
        H_top = min(options.H_max, 2.0 * options.fold_H_switch)
        ys_np = np.linspace(np.log(0.05), np.log(H_top), n)
        if H_last is not None:
            n_sweep = min(n, int(np.searchsorted(ys_np, np.log(H_last))) + 1)
        return jnp.asarray(ys_np), n_sweep
    lo = theta_inf_rad(jax.lax.stop_gradient(params))
    # denser near theta_inf, where theta_stop(H) of thick layers lies
    return lo + (jnp.deg2rad(85.0) - lo) * jnp.linspace(1e-3, 1.0, n) ** 2, n_sweep


def _at(y, fixed, mode):
    """(H, theta) at the value y of the swept variable."""
    return (jnp.exp(y), fixed) if mode == "H" else (fixed, y)


def _halved(b: _Bisection, y, top: HumpTop, options) -> tuple:
    """One of the `Options.fold_bisections` halvings of the bracket [y_lo, y_hi] (stage
    `_HALVE` of `_solve_step`), each keeping the half whose upper end still has the stable
    pair found at y_hi: the next bracket, and whether another halving follows.

    Whether the pair exists at the midpoint y is the sign of F at the top of its hump
    (`top`: `_brackets.hump_iteration` over the hump's extent at the sweep's y_hi): a few shots,
    where a scan for every root, Newton on the largest and its stability cost 5-20 times
    more. The pair is followed, not found again: below y_hi it shrinks towards its fold,
    which is what the bisections bracket. (Where the hump's top cannot be found, bisection
    stops.)"""
    pair = top.converged & (top.value > 0)
    b = _Bisection(
        n=b.n + 1,
        y_lo=jnp.where(top.converged & ~pair, y, b.y_lo),
        y_hi=jnp.where(pair, y, b.y_hi),
        x_hi=jnp.where(pair, top.x, b.x_hi),
        stop=~top.converged,
    )
    return b, (b.n < options.fold_bisections) & ~b.stop


# How far either side of a fold found its birth is checked (relative, in H or theta): far
# enough that a stable pair born lower is wide there, near enough that the fold's own error
# (1e-11) never puts a probe on the wrong side.
_PROBE = 1e-5
_ATTEMPTS = 3  # folds tried: in the sweep's bracket, then below each that was no birth
# halvings by the sweep's own test where Newton fails from the bisections' bracket (from a
# grid interval of 7 deg: 0.002 deg)
_FALLBACK_BISECTIONS = 12


# the stages of `solve_fold`'s search: the sweep, then (once bracketed) the bisections of
# its bracket, Newton with the probe below its fold, the probe above it, the fallback's
# halvings; done; and before the sweep, where a start is given, Newton from it
# (`fold_curve`'s continuation)
_SWEEP, _NEWTON, _ABOVE, _BISECT, _DONE, _CONTINUE, _HALVE = 0, 1, 2, 3, 4, 5, 6


class _Attempt(eqx.Module):
    """Loop state of `solve_fold`'s search: the `stage`, the folds tried (`n`), Newton's
    start `top` (the top of the stable pair's hump at the bracket's upper end y = top[1];
    in stage `_CONTINUE` the neighbours' prediction of the fold) and that hump's extent
    `x_run`; the last fold `u` found (in stage `_CONTINUE` the neighbouring point's), G's
    Jacobian `J` there and whether it is accepted so far (`ok`); the fallback bisection's
    lower end `lo`, its halvings done `k` and whether it ran (`bisected`)."""

    stage: jax.Array
    n: jax.Array
    top: jax.Array
    x_run: jax.Array
    u: jax.Array
    J: jax.Array
    ok: jax.Array
    lo: jax.Array
    k: jax.Array
    bisected: jax.Array


def _shifted(y, rel, mode):
    """The value of y = log H (or theta) moved by a relative `rel` of H (or theta)."""
    return y + np.log1p(rel) if mode == "H" else y * (1.0 + rel)


def _probe_points(u, J, mode):
    """Where the fold u = (x, y) is probed (`_search_step`): y a relative `_PROBE` below
    and above it, and the bracket of the pair's upper root above it, [x + d/2, x + 2 d]
    with d = sqrt(2 F_y dy / |F_xx|) (G's Jacobian J at the fold)."""
    below, above = _shifted(u[1], -_PROBE, mode), _shifted(u[1], _PROBE, mode)
    d = jnp.sqrt(2.0 * J[0, 1] * (above - u[1]) / jnp.abs(J[1, 0]))
    return below, above, (u[0] + 0.5 * d, u[0] + 2.0 * d)


def _newton_tests(u, converged, J, a: _Attempt, y_lo, width):
    """Whether Newton's answer can be the stable branch's fold: a birth (F has a maximum
    in x and rises with y), in the bracket [y_lo, top[1]] (with a margin of 4 bisected
    `width`s below: just above a fold the pair is too narrow for the coarse scan) and
    between the pair's roots (`x_run`, one e-fold more; measured from the hump's top
    alone, this rejected the right fold of a wide hump, 1.35 e-folds away)."""
    inside = (u[1] >= y_lo - 4.0 * width - 1e-6) & (u[1] <= a.top[1] + 1e-6)
    birth = (J[1, 0] < 0) & (J[0, 1] > 0)
    near = (u[0] > a.x_run[0] - 1.0) & (u[0] < a.x_run[1] + 1.0)
    return converged & inside & birth & near


class _Newton(eqx.Module):
    """What a search step's Newton leaves for the rest of the step (`_after_probe`): the
    fold `u`, G's Jacobian `J` there, whether it is accepted so far (`ok`), whether the
    fallback starts (`fallback`), the probe below the fold and the fallback's midpoint."""

    u: jax.Array
    J: jax.Array
    ok: jax.Array
    fallback: jax.Array
    below: jax.Array
    mid: jax.Array


class _Probe(eqx.Module):
    """Where a step tests for a stable state (`_top_pair`): at y, with the known bracket
    `upper` of the pair's upper root where `use`; nothing is integrated where not `test`."""

    y: jax.Array
    upper: tuple
    use: jax.Array
    test: jax.Array


def _continued(u, converged, J, u_prev, mode):
    """Whether Newton's fold u, started from (a prediction from) a neighbouring point's fold
    u_prev (`fold_curve`), is the same branch's as u_prev: converged, near (tH and H within
    a factor e, theta within 5 degrees), a birth (F has a maximum in x and rises with y),
    and monotone: the stable branch's H_stop grows as theta falls, its theta_stop falls as H
    grows, so a continued fold that turns back is another fold."""
    jump = jnp.array([1.0, 1.0 if mode == "H" else jnp.deg2rad(5.0)])
    near = jnp.all(jnp.abs(u - u_prev) < jump)
    birth = (J[1, 0] < 0) & (J[0, 1] > 0)
    monotone = u[1] >= u_prev[1] if mode == "H" else u[1] <= u_prev[1]
    return converged & near & birth & monotone


def _newton_part(a: _Attempt, grid_lo, b: _Bisection, fixed, params, options, mode, found):
    """The first half of a step of the search once bracketed (`_after_probe` is the
    second): Newton from `a.top`, and where to probe next, below its fold (stage
    `_NEWTON`) or above it (stage `_ABOVE`); in stage `_CONTINUE`, Newton from the
    neighbours' prediction `a.top` and its tests against the neighbour's fold `a.u`
    (`_continued`), no probe. A fold is accepted as the stable state's birth only where
    Newton's tests pass (`_newton_tests`), no stable state lies 1e-5 (relative) below it,
    and the pair's upper root is stable 1e-5 above.

    Below: where the stable pair shares its positive run of F with a smaller pair, the
    bisections' hump top can be the smaller pair's, and Newton lands on that pair's fold
    above the stable one's (0.09 deg too high at a random draw of the region that fits
    explore, H = 20: a = 0.301, b = 0.587, beta = 2.76, alpha0 = 0.0074, z0 = 0.305);
    Newton then starts again from the top of the hump of the stable state found by the
    probe, whose run of F holds no other pair (up to `_ATTEMPTS` folds).
    Above: the pair's roots lie about d = sqrt(2 F_y dy / |F_xx|) either side of the fold's
    x, and the root in [x + d/2, x + 2 d] is refined (F is about 0.75 F_y dy there and
    -3 F_y dy) and its spectrum computed: it is reliable so close to the fold (the marginal
    mode is the branch's own derivative; at h_stop(22 deg), 1e-6 above, the leading
    eigenvalue is -2.8e-4 on 64 to 512 cells alike). At a = 0.367, b = 1, beta = 4,
    alpha0 = 0.103, z0 = 0.136, H = 40, Newton's fold at 65.92 deg was an unstable pair's.
    Fallback (stage `_BISECT`): where Newton fails from the bisections' bracket (they stop
    where the tracked hump's top is lost: a pair born 0.03 deg below another's fold, whose
    roots part by 1.7 e-folds within 0.06 % above it, at a = 1, b = 0.736, beta = 3.65,
    alpha0 = 0.0075, z0 = 0.736, H = 20), the bracket [grid_lo, top] is halved
    `_FALLBACK_BISECTIONS` times by the sweep's own test and Newton starts again from the
    top of the stable pair's hump at its upper end (once per search).
    The probes and the fallback's halvings are the sweep's own test (`_top_pair`), at the
    sweep's own call site (`_solve_step`): compiled once, not four times."""
    newton, bisect, cont = a.stage == _NEWTON, a.stage == _BISECT, a.stage == _CONTINUE
    # (a NaN start stops Newton at once; a continuation starts from its prediction `top`)
    start = jnp.where((found & newton) | cont, a.top, jnp.nan)
    u, converged, J = _fold_newton(start, fixed, params, options, mode)
    y_lo = jnp.where(a.n == 0, b.y_lo, grid_lo)  # (a misled bisection's y_lo is too high)
    passed = found & _newton_tests(u, converged, J, a, y_lo, b.y_hi - b.y_lo)
    fallback = newton & found & ~passed & ~a.bisected
    continued = _continued(u, converged, J, a.u, mode)
    u = jnp.where(newton | cont, jnp.where(passed | cont, u, a.top), a.u)
    J = jnp.where(newton | cont, J, a.J)
    ok = jnp.where(newton, passed, jnp.where(cont, continued, a.ok))
    below, above, upper = _probe_points(u, J, mode)
    mid = 0.5 * (a.lo + a.top[1])
    y = jnp.where(bisect, mid, jnp.where(newton, below, above))
    probe = _Probe(y=y, upper=upper, use=a.stage == _ABOVE, test=(ok | bisect) & ~cont)
    return _Newton(u=u, J=J, ok=ok, fallback=fallback, below=below, mid=mid), probe


def _after_probe(a: _Attempt, t: _Newton, stable, x_top, x_run, grid_lo) -> _Attempt:
    """The search's next state from its Newton part `t` and the probe's answer."""
    newton, bisect = a.stage == _NEWTON, a.stage == _BISECT
    # below a fold with a stable state beneath it, a new start (above the sweep's
    # stable-free grid value)
    again = newton & t.ok & stable & (t.below > grid_lo) & (a.n + 1 < _ATTEMPTS)
    halved = bisect & stable  # the upper end moves down, to a stable state's hump
    k = a.k + bisect.astype(int)
    stage = jnp.where(again, _NEWTON, jnp.where(newton & t.ok & ~stable, _ABOVE, _DONE))
    stage = jnp.where(t.fallback, _BISECT, stage)
    stage = jnp.where(bisect, jnp.where(k < _FALLBACK_BISECTIONS, _BISECT, _NEWTON), stage)
    return _Attempt(
        stage=stage,
        n=a.n + newton.astype(int),
        top=jnp.where(
            again,
            jnp.stack([x_top, t.below]),
            jnp.where(halved, jnp.stack([x_top, t.mid]), a.top),
        ),
        x_run=jnp.where(again | halved, x_run, a.x_run),
        u=t.u,
        J=t.J,
        ok=jnp.where(newton, t.ok & ~stable, jnp.where(bisect, False, t.ok & stable)),
        lo=jnp.where(t.fallback, grid_lo, jnp.where(bisect & ~stable, t.mid, a.lo)),
        k=k,
        bisected=a.bisected | t.fallback,
    )


def birth_probes(u, fixed, params, options, mode, active=True):
    """`_search_step`'s two probes of the fold u = (x, y), found otherwise than by
    `solve_fold`: (whether a stable state exists a relative `_PROBE` below it, whether the
    pair's upper root is stable above it). Both False where not `active` (nothing is
    integrated there: u may be a placeholder).

    A fold followed along the fold curve from a thinner layer can be another pair's birth
    at the end: at a = 1, b = 0.736, beta = 3.65, alpha0 = 0.0075, z0 = 0.736, theta_stop(20)
    = 43.328 deg, so found, has a stable state of another pair below it (the multiple-
    shooting chain from H = 5 ended there: `_threshold._born_in_thin_layers` probes it).
    Near a cusp (F_xx -> 0) the fold's quadratic model, which brackets the upper root above
    it, fails: there the probe below alone is meaningful (`threshold_curve`)."""
    no = jnp.asarray(False)

    def probes():
        J = fold_system(u, fixed, params, options, mode).J
        below, above, upper = _probe_points(u, J, mode)

        def stable_at(probe):  # below (a scan) then above (the known bracket): one call site
            y, use = probe
            return _top_pair(*_at(y, fixed, mode), params, options, (*upper, use)).stable

        stable = jax.lax.map(stable_at, (jnp.stack([below, above]), jnp.array([False, True])))
        return stable[0], stable[1]

    return jax.lax.cond(active, probes, lambda: (no, no))


def born_here(u, fixed, params, options, mode, active=True):
    """Whether the fold u = (x, y) is the birth of a stable state by `birth_probes`: none
    below it, the pair's upper root stable above it (False where not `active`)."""
    stable_below, upper_stable = birth_probes(u, fixed, params, options, mode, active)
    return ~stable_below & upper_stable


class _Search(eqx.Module):
    """Loop state of `solve_fold`: the sweep's grid index `k` (stage `_SWEEP`); once the
    sweep ends, whether it `found` a bracket, the bracket's lower grid value `grid_lo`, the
    bisections' narrower bracket, and the `attempt` of the search from there."""

    k: jax.Array
    found: jax.Array
    grid_lo: jax.Array
    bracket: _Bisection
    attempt: _Attempt


def _bracketed(k, hit, x_hi, x_run, ys, halve):
    """The search's state where the sweep ended at grid index k (the first stable grid
    value where `hit`): a stable state at the lowest grid value is not a bracket; without
    a stable grid value the bracket is the grid's last interval (not `found`). Where
    `halve` (static) and a bracket is found, its bisections come first (stage `_HALVE`),
    else Newton."""
    found = hit & (k > 0)
    k = jnp.where(hit, jnp.maximum(k, 1), ys.shape[0] - 1)
    y_lo = ys[k - 1]
    zero, no = jnp.asarray(0), jnp.asarray(False)
    b = _Bisection(zero, y_lo, ys[k], jnp.asarray(x_hi, dtype=float), no)
    top = jnp.stack([b.x_hi, b.y_hi])
    stage = jnp.where(found & halve, _HALVE, _NEWTON)
    first = _Attempt(stage, zero, top, x_run, top, jnp.eye(2), found, y_lo, zero, no)
    return _Search(k=k, found=found, grid_lo=y_lo, bracket=b, attempt=first)


def _solve_step(s: _Search, restart: _Search, ys, n_sweep, fixed, params, options, mode):
    """One step of `solve_fold`: a grid value of the sweep (stage `_SWEEP`), or a step of
    the search once bracketed (`_newton_part`, then `_after_probe`). Both test for a stable
    state by the same call of `_top_pair`: the scan, the refinement of the largest root and
    its spectrum, the largest part of the program, are compiled once (the sweep and the
    search in loops of their own compiled it twice; h_stop's program with one call
    compiles in about two thirds of the time: docs/benchmarks.md, "One call site per
    kernel").

    The sweep stops at the first grid value with a stable state, so the thick, expensive end
    of an ascending H grid is integrated only when the fold lies there, and no lane waits
    for the slowest grid value, as a vmapped grid did (4x slower). Where it stops, the
    bisections of the bracket follow, one a step (stage `_HALVE`, `_halved`), their hump
    tops by the same call of `_top_pair`: its loop on shots is also the root's Newton
    (`_shooting.iterate`), so the order-one shot is compiled once (the bisections in a
    loop of their own compiled it twice).

    A continuation's Newton (stage `_CONTINUE`) is the search's own call of Newton: its
    fold, where `_continued` holds, is the answer, else the search starts at `restart`."""
    a = s.attempt
    sweeping, halving = a.stage == _SWEEP, a.stage == _HALVE
    t, probe = _newton_part(a, s.grid_lo, s.bracket, fixed, params, options, mode, s.found)
    mid = 0.5 * (s.bracket.y_lo + s.bracket.y_hi)
    y = jnp.where(sweeping, ys[jnp.minimum(s.k, ys.shape[0] - 1)], probe.y)
    y = jnp.where(halving, mid, y)
    lo, hi = (jnp.where(halving, a.x_run[i], probe.upper[i]) for i in (0, 1))
    use = (probe.use & ~sweeping) | halving
    nan, no = jnp.asarray(jnp.nan), jnp.asarray(False)
    test = jax.lax.cond(
        sweeping | probe.test | halving,
        lambda: _top_pair(*_at(y, fixed, mode), params, options, (lo, hi, use), halving),
        lambda: _PairTest(no, a.top[0], a.x_run, HumpTop(nan, nan, no)),
    )
    stable, x_top, x_run = test.stable, test.x_top, test.x_run
    searched = dataclasses.replace(s, attempt=_after_probe(a, t, stable, x_top, x_run, s.grid_lo))
    # a bisection of the bracket; after the last, Newton from the top of the pair's hump
    b, more = _halved(s.bracket, mid, test.top, options)
    top = jnp.stack([b.x_hi, b.y_hi])
    stage = jnp.where(more, _HALVE, _NEWTON)
    halved = dataclasses.replace(
        s, bracket=b, attempt=dataclasses.replace(a, stage=stage, top=top, u=top)
    )
    # the sweep's next grid value, or the bracket where it stops
    k = jnp.where(stable, s.k, s.k + 1)
    stop = stable | (k >= n_sweep)
    x_hi, x_run = jnp.where(stable, x_top, 0.0), jnp.where(stable, x_run, jnp.zeros(2))
    swept = _bracketed(k, stable, x_hi, x_run, ys, options.fold_bisections > 0)
    on = dataclasses.replace(s, k=k)
    swept = jax.tree_util.tree_map(lambda p, q: jnp.where(stop, p, q), swept, on)
    done = dataclasses.replace(
        s,
        found=jnp.asarray(True),
        attempt=dataclasses.replace(a, stage=_DONE, u=t.u, J=t.J, ok=t.ok),
    )
    continued = jax.tree_util.tree_map(lambda p, q: jnp.where(t.ok, p, q), done, restart)
    out = jax.tree_util.tree_map(lambda p, q: jnp.where(sweeping, p, q), swept, searched)
    out = jax.tree_util.tree_map(lambda p, q: jnp.where(halving, p, q), halved, out)
    return jax.tree_util.tree_map(
        lambda p, q: jnp.where(a.stage == _CONTINUE, p, q), continued, out
    )


def solve_fold(fixed, params, options, mode, active=True, H_last=None, start=None):
    """The stable branch's fold at the fixed variable: an ascending sweep of a coarse grid
    of y = log H (or theta) brackets it, bisections narrow the bracket, then Newton and
    probes either side of its fold (`_newton_part`) until a fold is accepted as the birth
    of the stable state or none can be, all in one loop (`_solve_step`). Returns (u, ok,
    found, result), u the implicit function theorem's (derivatives) where `ok`.

    Where not `active` (an angle at or below theta_inf, invalid input) nothing is swept and
    no bracket is `found` (`beyond_range`). With `H_last` (mode "H", a static float) the
    sweep ends at the first grid value >= H_last: where no stable state is found up to
    there, no bracket is `found`. With `start` = (u0, guess, use): where `use`, Newton from
    `guess` (the fold u0 of a neighbouring point, or a prediction from it) first, its
    answer taken where it passes `_continued` (against u0), and the search as above only
    where it does not."""
    # The search and Newton carry no derivatives (under `jax.jvp` they would carry tangents
    # through every loop); only `implicit_fold` at the answer is differentiated.
    fixed_, params_ = jax.lax.stop_gradient((fixed, params))
    ys, n_sweep = _grid(fixed_, params_, options, mode, H_last)

    idle = _bracketed(jnp.asarray(0), jnp.asarray(False), 0.0, jnp.zeros(2), ys, False)
    sweep = dataclasses.replace(
        idle,
        k=jnp.asarray(0),
        attempt=dataclasses.replace(idle.attempt, stage=jnp.asarray(_SWEEP)),
    )
    first = jax.tree_util.tree_map(lambda p, q: jnp.where(active, p, q), sweep, idle)
    if start is not None:
        u0, guess, use = jax.lax.stop_gradient(start)
        attempt = dataclasses.replace(first.attempt, stage=jnp.asarray(_CONTINUE), u=u0, top=guess)
        cont = dataclasses.replace(first, attempt=attempt)
        init = jax.tree_util.tree_map(lambda p, q: jnp.where(use, p, q), cont, first)
    else:
        init = first
    s = jax.lax.while_loop(
        lambda s: s.attempt.stage != _DONE,
        lambda s: _solve_step(s, first, ys, n_sweep, fixed_, params_, options, mode),
        init,
    )
    a, found = s.attempt, s.found
    determined = fold_determined(a.u, a.J, fixed_, params_, options, mode, a.ok)
    u = implicit_fold(a.u, fixed, params, options, mode, a.ok)
    result = RESULTS.where(
        found,
        RESULTS.where(a.ok, _status_of(determined), RESULTS.not_converged),
        RESULTS.beyond_range,
    )
    return u, a.ok, found, result


def _status_of(determined):
    """A converged fold's status: `ill_conditioned` (its value kept) where its threshold is
    not determined to the accuracy documented."""
    return RESULTS.where(determined, RESULTS.successful, RESULTS.ill_conditioned)


class _Neighbours(eqx.Module):
    """`fold_curve`'s carry: the folds of the last two points (`u`, then `u_before`), whether
    each was found (`ok`, `ok_before`) and their fixed variables."""

    u: jax.Array
    ok: jax.Array
    fixed: jax.Array
    u_before: jax.Array
    ok_before: jax.Array
    fixed_before: jax.Array


# Largest ratio of the next step of the fixed variable to the last one over which the secant
# is extrapolated (beyond it the prediction is taken at this ratio)
_MAX_EXTRAPOLATION = 2.0


def _predicted(last: _Neighbours, f):
    """The fold at f predicted by the secant through the last two folds: on the paper's
    curve (16 and 64 angles, 20.6 to 30 deg) it cuts Newton's iterations from 82 to 57 over
    13 points and from 282 to 206 over 61 (`benchmarks/fold_curve_iterations.py`). The
    previous fold itself where only it is known, or where the two fixed values coincide
    (repeated angles of a dataset)."""
    step = last.fixed - last.fixed_before
    both = last.ok & last.ok_before & (step != 0.0)
    ratio = jnp.clip((f - last.fixed) / jnp.where(both, step, 1.0), 0.0, _MAX_EXTRAPOLATION)
    return jnp.where(both, last.u + ratio * (last.u - last.u_before), last.u)


def fold_curve(fixed, params, options, mode, bracket_every_point=False):
    """The stable branch's fold at many values of the fixed variable (angles in radians
    with mode "H", thicknesses with mode "theta"), by continuation (`lax.scan`) from the
    steep end (the steepest angle, or the thinnest layer), where the fold is easy to find.
    With `bracket_every_point` (a traced bool: one compiled program serves both) no point
    continues from its neighbour: each is the bracketing search's from scratch, the
    definition of the stable branch's fold, against which a continuation is checked.

    Each point's Newton starts from the secant through the two previous points' folds
    (`_predicted`; from the previous fold alone where there is one); a step whose Newton
    fails or jumps branch (tH or H by more than a factor e, theta by more than 5 degrees,
    or H_stop falling as theta falls, theta_stop rising as H grows) falls back to the full
    bracketing search, which also starts the chain. Angles at or below
    theta_inf (mode "H") have no fold and are skipped (`found` False). Returns
    (u, ok, found, result) per point, in the input order, without derivatives (apply
    `implicit_fold`).
    """
    fixed, params = jax.lax.stop_gradient((fixed, params))  # derivatives: `implicit_fold`
    order = jnp.argsort(-fixed if mode == "H" else fixed)
    sorted_fixed = fixed[order]
    lim = theta_inf_rad(params)

    def step(last: _Neighbours, f):
        jammed = (f <= lim) if mode == "H" else jnp.asarray(False)
        use = last.ok & ~jnp.asarray(bracket_every_point)
        start = (last.u, _predicted(last, f), use)
        # (one program: the continuation's Newton is the search's own, `solve_fold`)
        u, ok, found, result = solve_fold(f, params, options, mode, ~jammed, start=start)
        skip = jammed & ~ok  # no fold, no search below theta_inf (a continued fold counts)
        out = (
            jnp.where(skip, 0.0, u),
            ok & ~skip,
            found & ~skip,
            RESULTS.where(skip, RESULTS.jammed, result),
        )
        return _Neighbours(out[0], out[1], f, last.u, last.ok, last.fixed), out

    zero, no = jnp.zeros(2), jnp.asarray(False)
    init = _Neighbours(zero, no, jnp.asarray(0.0), zero, no, jnp.asarray(0.0))
    _, (us, oks, founds, results) = jax.lax.scan(step, init, sorted_fixed)
    inverse = jnp.argsort(order)
    return jax.tree_util.tree_map(lambda a: a[inverse], (us, oks, founds, results))
