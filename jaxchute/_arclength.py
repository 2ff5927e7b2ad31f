r"""Pseudo-arclength continuation of a curve of solutions of two equations in three unknowns.

The threshold of jamming is the fold curve G(x, log H, theta) = (F, dF/dx) = 0: two
equations in three unknowns, a curve. Continued in one of its coordinates (theta_stop in H,
H_stop in theta) it can be followed only while that coordinate keeps growing: at a point
where the curve turns back in it, or where two folds meet in a cusp (the curve's projection
on the (H, theta) plane stops, its tangent along x alone), the continuation fails. In the
arclength s of the curve itself nothing is singular there (Keller's pseudo-arclength
continuation):

- tangent: the null vector of the 2x3 Jacobian, the cross product of its rows (no SVD,
  no eigen-decomposition: the same arithmetic on every device), oriented so that
  det[J; t] keeps the sign it has at the start (the orientation of a regular curve,
  Allgower & Georg). Oriented along the previous tangent instead, a step near a cusp at
  H = 26.2 (a = 0.3, b = 0.368, beta = 2.58, alpha0 = 0.112, z0 = 0.409), where another
  fold curve passes within 1e-4 deg, went on along that curve backwards, to thinner
  layers: a birth fold with H falling, which no regular walk from a birth can reach.
  With the determinant's sign the walk stays on its curve (there through the cusp, a
  turning point in H and one in theta, each reported) to H = 40;
- predictor u + ds t; corrector: Newton (the package's `_newton` driver) on G(u) = 0 bordered
  by t . (u - u_pred) = 0, a 3x3 system;
- step control: a step is accepted when the corrector converges within `_ITERS`
  iterations, the corrected point lies within `_DRIFT` ds of the prediction and the
  tangent turns by less than `_MAX_TURN`; it then grows by 1.5 (fast convergence) or
  stays, and a rejected step is cut by 4. A step below `min_step` stops the walk as failed.
- the walk ends exactly on the plane c . u = `end` (the corrector bordered by that plane
  instead), at the first step whose prediction would cross it; a step whose corrected
  point crosses it is rejected (and retried shorter, it lands).

Every accepted point keeps the caller's `watch` quantities: sign changes between
consecutive points locate turning points and cusps (see `_threshold_curve`).

(Hand-written: diffrax, optimistix and lineax continue no solution curves; the corrector is
the package's one Newton driver.)
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._newton import Step, newton

_ITERS = 8  # corrector iterations
_FAST = 3  # a step whose corrector converges within this many iterations grows
_DRIFT = 0.5  # largest |corrected - predicted| / ds
_MAX_TURN = 0.9  # smallest cosine between successive tangents (about 25 degrees)
_TOL = 1e-11  # corrector: the last Newton step's largest component


class CurveJet(eqx.Module):
    """G, its 2x3 Jacobian and the watched quantities at one point, from the caller."""

    G: Float[Array, " 2"]
    J: Float[Array, "2 3"]
    ok: Bool[Array, ""]
    watch: Float[Array, " m"]


class Curve(eqx.Module):
    """The accepted points of a walk, in order (rows past `n` repeat the last point)."""

    u: Float[Array, "p 3"]
    tangent: Float[Array, "p 3"]
    watch: Float[Array, "p m"]
    n: Int[Array, ""]  # points stored (the start included)
    reached_end: Bool[Array, ""]  # the last point lies on the end plane
    below_floor: Bool[Array, ""]  # the last point lies below the floor (the curve turned back)
    failed: Bool[Array, ""]  # the step fell below `min_step` (or the end could not be met)


class _Walk(eqx.Module):
    """Loop state of the walk: the last accepted point, its tangent, the next step."""

    k: Int[Array, ""]  # steps tried
    n: Int[Array, ""]  # points stored
    u: Float[Array, " 3"]
    t: Float[Array, " 3"]
    ds: Float[Array, ""]
    us: Float[Array, "p 3"]
    ts: Float[Array, "p 3"]
    watch: Float[Array, "p m"]
    reached_end: Bool[Array, ""]
    below_floor: Bool[Array, ""]
    failed: Bool[Array, ""]


def unit_tangent(J: Float[Array, "2 3"], orientation) -> Float[Array, " 3"]:
    """The unit null vector of J with det[J; t] of the sign `orientation` (+-1)."""
    t = jnp.cross(J[0], J[1])
    return orientation * t / jnp.linalg.norm(t)


def correct(jet_of: Callable, u0, row, value):
    """Newton from u0 on G(u) = 0 and row . u = value. Returns (u, converged, iterations,
    the jet at the last evaluated iterate)."""

    def linearise(u):
        jet = jet_of(u)
        G = jnp.concatenate([jet.G, (row @ u - value)[None]])
        J = jnp.concatenate([jet.J, row[None]], axis=0)
        return G, J, jet.ok, jet

    def rule(u, d, G, state):
        size = jnp.max(jnp.abs(d))
        return Step(jnp.asarray(1.0), size, size < _TOL, jnp.asarray(False))

    s = newton(linearise, rule, u0, _ITERS, jet_of(u0))
    return s.u, s.converged, s.k, s.last


def trace(
    jet_of: Callable,
    u0: Float[Array, " 3"],
    direction: Float[Array, " 3"],
    first_step,
    max_step: float,
    min_step: float,
    end_row: Float[Array, " 3"],
    end,
    floor,
    max_points: int,
    max_tries: int,
    active=True,
) -> Curve:
    """Walk the curve G = 0 from its point u0, first along `direction` (the tangent is
    oriented to have a positive component on it), until `end_row . u` reaches `end` (the
    last point lands on that plane) or falls below `floor` (the curve turned back), until
    `max_points` points are stored, or until the step falls below `min_step` (`failed`). At
    most `max_tries` steps are tried. Where not `active` nothing is walked (`failed`)."""
    jet0 = jet_of(u0)
    orientation = jnp.where(jnp.cross(jet0.J[0], jet0.J[1]) @ direction < 0, -1.0, 1.0)
    t0 = unit_tangent(jet0.J, orientation)
    m = jet0.watch.shape[0]
    us = jnp.broadcast_to(u0, (max_points, 3))
    watch = jnp.broadcast_to(jet0.watch, (max_points, m))
    init = _Walk(
        k=jnp.asarray(0),
        n=jnp.asarray(1),
        u=u0,
        t=t0,
        ds=jnp.asarray(first_step, float),
        us=us,
        ts=jnp.broadcast_to(t0, (max_points, 3)),
        watch=watch,
        reached_end=jnp.asarray(False),
        below_floor=jnp.asarray(False),
        failed=~(active & jet0.ok & jnp.all(jnp.isfinite(t0))),
    )

    def cond(w: _Walk):
        return (w.k < max_tries) & (w.n < max_points) & ~w.reached_end & ~w.below_floor & ~w.failed

    def body(w: _Walk):
        # a step that would cross the end plane lands on it instead: the predictor stops
        # at the plane, and the corrector is bordered by the plane
        alpha = (end - end_row @ w.u) / (end_row @ (w.ds * w.t))
        crosses = (alpha > 0) & (alpha <= 1)
        step = jnp.where(crosses, alpha, 1.0) * w.ds
        u_pred = w.u + step * w.t
        row = jnp.where(crosses, end_row, w.t)
        value = jnp.where(crosses, end, w.t @ u_pred)
        u, converged, iters, jet = correct(jet_of, u_pred, row, value)
        t = unit_tangent(jet.J, orientation)
        good = (
            converged
            & jnp.all(jnp.isfinite(t))
            & (jnp.linalg.norm(u - u_pred) <= _DRIFT * step)
            & (t @ w.t > _MAX_TURN)
            # a step that was not a landing must not end past the end plane (the corrector
            # moves across the tangent plane, and can carry the point over): retried
            # shorter, it lands
            & (crosses | ((end - end_row @ u) * (end - end_row @ w.u) > 0))
        )
        ds = jnp.where(good, jnp.where(iters <= _FAST, 1.5, 1.0) * w.ds, 0.25 * w.ds)
        ds = jnp.minimum(ds, max_step)
        n = jnp.where(good, w.n + 1, w.n)
        store = lambda buf, v: jnp.where(good, buf.at[w.n].set(v), buf)  # noqa: E731
        return _Walk(
            k=w.k + 1,
            n=n,
            u=jnp.where(good, u, w.u),
            t=jnp.where(good, t, w.t),
            ds=ds,
            us=store(w.us, u),
            ts=store(w.ts, t),
            watch=store(w.watch, jet.watch),
            reached_end=good & crosses,
            below_floor=good & (end_row @ u < floor),
            failed=ds < min_step,
        )

    w = jax.lax.while_loop(cond, body, init)
    finished = w.reached_end | w.below_floor
    # rows past n repeat the last point (a fixed-size result, no NaN)
    rows = jnp.minimum(jnp.arange(max_points), w.n - 1)
    return Curve(
        u=w.us[rows],
        tangent=w.ts[rows],
        watch=w.watch[rows],
        n=w.n,
        reached_end=w.reached_end,
        below_floor=w.below_floor,
        failed=w.failed | ((w.k >= max_tries) & ~finished & (w.n < max_points)),
    )
