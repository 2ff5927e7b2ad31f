"""Where the roots of F lie: the brackets that the root census refines.

Two kinds, both read off the residual scan (`_shooting.scan_residual`):
- a sign change of F between neighbouring scan points;
- a pair at a hump top. Where |F| dips towards zero at a scan point between two
  neighbours of the same sign, the extremum of F between those neighbours (`hump_iteration`)
  decides: if F has the other sign there, the hump holds a pair of roots, one on either
  side of the extremum. This is how the census sees the pair that a fold has just created,
  narrower than any scan spacing: a grid alone could not promise it, the extremum can.
"""

import functools as ft

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._options import Options
from ._shooting import (
    ResidualScan,
    Root,
    ShotIteration,
    iterate,
    newton_iteration,
    newton_root,
)


class HumpTop(eqx.Module):
    """The extremum of F between two scan points (`hump_iteration`, `hump_answer`)."""

    x: Float[Array, ""]  # log tH where dF/dx = 0
    value: Float[Array, ""]  # F there
    converged: Bool[Array, ""]


class _FalsiState(eqx.Module):
    """Regula falsi on dF/dx over [lo, hi] (`hump_iteration`); `x` is the point to evaluate next.
    The first two passes evaluate the ends."""

    k: Array
    lo: Array
    hi: Array
    g_lo: Array  # dF/dx at lo
    g_hi: Array
    x: Array
    x_eval: Array  # the point evaluated last, and F there
    value: Array
    done: Array
    bracketed: Array  # dF/dx changes sign on [lo, hi]


def _falsi_point(lo, hi, g_lo, g_hi):
    x = hi - g_hi * (hi - lo) / (g_hi - g_lo)
    return jnp.where(jnp.isfinite(x) & (x > lo) & (x < hi), x, 0.5 * (lo + hi))


def _falsi_update(s: _FalsiState, shot, xtol) -> _FalsiState:
    g = shot.slope
    first, second = s.k == 0, s.k == 1
    same = jnp.sign(g) == jnp.sign(s.g_lo)
    g_lo = jnp.where(first | (~second & same), g, s.g_lo)
    g_hi = jnp.where(second | (~first & ~same), g, s.g_hi)
    lo = jnp.where(~first & ~second & same, s.x, s.lo)
    hi = jnp.where(~first & ~second & ~same, s.x, s.hi)
    # Illinois: halve the stale end's value, so that end moves too (superlinear)
    g_lo = jnp.where((s.k >= 3) & ~same & (s.x_eval == s.hi), 0.5 * g_lo, g_lo)
    g_hi = jnp.where((s.k >= 3) & same & (s.x_eval == s.lo), 0.5 * g_hi, g_hi)
    bracketed = jnp.where(second, jnp.sign(g) != jnp.sign(s.g_lo), s.bracketed)
    x_next = jnp.where(first, s.hi, _falsi_point(lo, hi, g_lo, g_hi))
    small = jnp.abs(x_next - s.x) < xtol * (1.0 + jnp.abs(s.x))
    done = (
        (second & ~bracketed)
        | ~jnp.isfinite(g)
        | ~shot.ok
        | ((s.k >= 2) & (small | (g == 0) | (hi - lo < xtol)))
    )
    return _FalsiState(s.k + 1, lo, hi, g_lo, g_hi, x_next, s.x, shot.value, done, bracketed)


def hump_iteration(lo, hi, xtol=1e-12, active=True) -> ShotIteration:
    """Where F turns on [lo, hi], and its value there: the root of dF/dx by the Illinois
    regula falsi on the kernel's first variational equation, as an iteration for
    `_shooting.iterate` (`hump_answer` reads its answer).

    A pair of roots born at a fold is narrower than any scan spacing just past it (2e-4 in
    log tH 1e-8 above H_stop at 22 deg, where the refined scan's points lie 1.2e-3 apart);
    there the scan sees only the hump of F dipping towards zero. Its top decides: where F at
    the extremum has crossed zero the hump holds a pair, one root on either side of it,
    however narrow the pair is. (Regula falsi rather than Newton on dF/dx: Newton would
    need F'', the kernel's second order, compiled into every census for this one use. A
    hand-written loop, as `bracketed_newton`: optimistix has no bracketed secant method,
    and its `Bisection` converges linearly.)
    `converged` is False where dF/dx does not change sign on [lo, hi] or an integration
    fails; where not `active` nothing is evaluated."""
    lo, hi = jax.lax.stop_gradient((lo, hi))
    nan = jnp.asarray(jnp.nan)
    init = _FalsiState(
        jnp.asarray(0), lo, hi, nan, nan, lo, nan, nan, ~jnp.asarray(active), jnp.asarray(False)
    )
    return ShotIteration(init, ft.partial(_falsi_update, xtol=xtol))


def hump_answer(s: _FalsiState) -> HumpTop:
    return HumpTop(
        x=s.x_eval,
        value=s.value,
        converged=s.done & s.bracketed & jnp.isfinite(s.value) & (s.k > 2),
    )


class Brackets(eqx.Module):
    """Brackets of the roots of F (F changes sign on each), the largest first."""

    lo: Float[Array, " n"]
    hi: Float[Array, " n"]
    f_lo: Float[Array, " n"]
    f_hi: Float[Array, " n"]
    on: Bool[Array, " n"]  # a bracket (False: padding)
    n_found: Int[Array, ""]  # brackets found, also those beyond the `n` kept


def _largest_sign_changes(change, max_roots):
    """Indices of the (at most) `max_roots` largest-x sign changes, descending, padded with
    0, and the number of sign changes. The largest are kept: the stable state is the upper
    root of the top pair wherever one exists, and dropping the top roots reported a flowing
    layer with ten steady states as jammed."""
    n = change.shape[0]
    (ridx,) = jnp.nonzero(change[::-1], size=max_roots, fill_value=n - 1)
    return (n - 1) - ridx, jnp.sum(change)


# A dip is searched only where the parabola puts F's extremum at least 10 % closer to zero
# than the scan point: the near-zero hump of a pair 1e-8 past its fold scores -0.73, while
# the dips of 64 random thin points (H 2-40, theta 19.5-32 deg) scored 0.99-1.0 (flat
# stretches of F, where a search costs a Newton solve's worth of shots for nothing).
_DIP_SCORE = 0.9


def dips(scan: ResidualScan, k: int):
    """The `k` scan points where |F| dips closest to zero between two neighbours of its
    sign, and whether each is one worth a search. "Closest" is the value at the vertex of
    the parabola through the three points over the middle one (exact for the quadratic top
    of a hump near its fold; 1 for a flat dip, below 0 where the parabola itself crosses
    zero), below `_DIP_SCORE`."""
    xs, f, ok = scan.x, scan.value, scan.usable
    x0, x1, x2 = xs[:-2], xs[1:-1], xs[2:]
    a, m, b = f[:-2], f[1:-1], f[2:]
    one_sign = (jnp.sign(a) == jnp.sign(m)) & (jnp.sign(m) == jnp.sign(b)) & (m != 0)
    dip = ok[:-2] & ok[1:-1] & ok[2:] & one_sign & (jnp.abs(m) < jnp.abs(a))
    dip = dip & (jnp.abs(m) <= jnp.abs(b))
    d1, d2 = (m - a) / (x1 - x0), (b - m) / (x2 - x1)
    c = (d2 - d1) / (x2 - x0)  # half the parabola's second derivative
    slope = d1 + c * (x1 - x0)  # its slope at x1
    vertex = m - slope**2 / (4.0 * c)
    score = jnp.where(dip & jnp.isfinite(vertex), vertex / m, jnp.inf)
    neg, idx = jax.lax.top_k(-score, k)
    return idx + 1, -neg < _DIP_SCORE


class _Refinement(eqx.Module):
    """Loop state of `brackets_and_roots`: the next pass (0: the hump tops, 1: Newton on
    every bracket), the brackets (from pass 0) and their roots (from pass 1)."""

    stage: Array
    brackets: Brackets
    roots: Root


def brackets_and_roots(scan: ResidualScan, H, theta, params, options: Options, max_roots: int):
    """The `max_roots` largest brackets of roots (the scan's sign changes, and the pairs
    found at the tops of the `options.hump_tops` dips of |F| closest to zero: `dips`) and
    every bracket's root by Newton (as `_shooting.bracketed_newton`), the roots of the
    census (`Root`s, padding lanes not converged): both by one vmapped
    call of `_shooting.iterate`, in the two passes of one loop (the hump tops' regula
    falsi, then Newton). Each call site of the order-one shot is a diffrax solve compiled:
    with one for the hump tops and one for Newton the census held 4 solves, now 3 (traced
    in 1.9 s instead of 2.5 s, compiled in 4.1-4.9 s instead of 5.1 s: docs/benchmarks.md).
    The same points are evaluated, so the same answers."""
    lanes = max(max_roots, options.hump_tops)

    def padded(a, fill):
        return jnp.concatenate([a, jnp.full(lanes - a.shape[0], fill, a.dtype)])

    def kept(tree, n):
        return jax.tree_util.tree_map(lambda a: a[:n], tree)

    j, dip = dips(scan, options.hump_tops)
    humps = (padded(scan.x[j - 1], 0.0), padded(scan.x[j + 1], 1.0), padded(dip, False))

    def one_pass(c: _Refinement) -> _Refinement:
        first = c.stage == 0
        b = c.brackets
        fill = (0.0, 1.0, 1.0, -1.0, False)
        roots = tuple(padded(a, v) for a, v in zip((b.lo, b.hi, b.f_lo, b.f_hi, b.on), fill))

        def lane(lo, hi, f_lo, f_hi, on, h_lo, h_hi, h_on):
            newton = newton_iteration(lo, hi, f_lo, f_hi, active=on & ~first)
            falsi = hump_iteration(h_lo, h_hi, active=h_on & first)
            return iterate((newton, falsi), first.astype(int), H, theta, params, options)

        newton, falsi = jax.vmap(lane)(*roots, *humps)
        top = kept(jax.vmap(hump_answer)(falsi), options.hump_tops)
        brackets = brackets_of(scan, j, dip, top, max_roots)
        found = kept(jax.vmap(newton_root)(newton), max_roots)
        return _Refinement(
            c.stage + 1,
            jax.tree_util.tree_map(lambda n, o: jnp.where(first, n, o), brackets, c.brackets),
            jax.tree_util.tree_map(lambda n, o: jnp.where(first, o, n), found, c.roots),
        )

    nan, no = jnp.full(max_roots, jnp.nan), jnp.zeros(max_roots, dtype=bool)
    start = _Refinement(
        jnp.asarray(0),
        Brackets(nan, nan, nan, nan, no, jnp.asarray(0)),
        Root(nan, nan, nan, no, no),
    )
    end = jax.lax.while_loop(lambda c: c.stage < 2, one_pass, start)
    return end.brackets, end.roots


def brackets_of(scan: ResidualScan, j, dip, top: HumpTop, max_roots: int) -> Brackets:
    """The brackets from the scan's sign changes and the hump tops `top` of its dips `j`
    (where `dip`): each top whose F has crossed zero is a pair, one root either side."""
    xs, f, usable = scan.x, scan.value, scan.usable
    change = usable[:-1] & usable[1:] & (jnp.sign(f[:-1]) != jnp.sign(f[1:]))
    idx, n_change = _largest_sign_changes(change, max_roots)
    lane = jnp.arange(max_roots) < n_change
    pair = dip & top.converged & (jnp.sign(top.value) != jnp.sign(f[j]))
    lo = jnp.concatenate([xs[idx], xs[j - 1], top.x])
    hi = jnp.concatenate([xs[idx + 1], top.x, xs[j + 1]])
    f_lo = jnp.concatenate([f[idx], f[j - 1], top.value])
    f_hi = jnp.concatenate([f[idx + 1], top.value, f[j + 1]])
    on = jnp.concatenate([lane, pair, pair])
    keep = jnp.argsort(jnp.where(on, -lo, jnp.inf))[:max_roots]
    return Brackets(
        lo=lo[keep],
        hi=hi[keep],
        f_lo=f_lo[keep],
        f_hi=f_hi[keep],
        on=on[keep],
        n_found=n_change + 2 * jnp.sum(pair),
    )
