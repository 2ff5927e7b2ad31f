"""Public threshold API: h_stop, theta_stop, hstop_curve, theta_inf."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _programs as programs
from ._bulk import theta_inf_rad
from ._config import as_float64, is_concrete
from ._fold_walk import THETA_SCALE, is_birth, walk
from ._folds import (
    THRESHOLD_RTOL,
    birth_probes,
    born_here,
    fold_curve,
    implicit_fold,
    solve_fold,
)
from ._implicit import implicit_solution
from ._inputs import (
    check_H,
    check_scalar,
    check_theta,
    inputs_valid,
    prepare_params,
    safe_inputs,
)
from ._multiple_shooting import n_unknowns
from ._options import Options
from ._params import Params, params_valid
from ._results import RESULTS, raise_if_failed
from ._states import may_be_thick
from ._thick_fold import (
    continue_fold,
    fold_start,
    implicit_extended,
    thickness_at,
)
from ._typing import Angles, CurveResult, Scalar, ScalarResult


class Threshold(eqx.Module):
    """The fold where the stable flowing state is born.

    `H_stop` in grain diameters, `theta_stop_deg` in degrees, `tH` the top temperature of the
    marginal state. `H_stop = inf` where no stable state exists for any H <= Options.H_max
    (status `beyond_range`), and for theta at or below `theta_inf` (status `jammed`); NaN only
    with status `not_converged` or `invalid_input`.
    """

    H_stop: Float[Array, "..."]
    theta_stop_deg: Float[Array, "..."]
    tH: Float[Array, "..."]
    result: RESULTS


def _finish(u, ok, found, result, H, theta, below_inf, valid):
    nan = jnp.nan
    H = jnp.where(ok, H, jnp.where(found, nan, jnp.inf))
    H = jnp.where(below_inf, jnp.inf, H)
    result = RESULTS.where(below_inf, RESULTS.jammed, result)
    result = RESULTS.where(valid, result, RESULTS.invalid_input)
    H = jnp.where(valid, H, nan)
    return Threshold(
        H_stop=H,
        theta_stop_deg=jnp.where(valid & ok, jnp.rad2deg(theta), nan),
        tH=jnp.where(valid & ok & ~below_inf, jnp.exp(u[0]), nan),
        result=result,
    )


class _FoldCurveAngle(eqx.Module):
    """theta_stop(H) - theta on the thick layers' fold curve as a function of log H, at a
    fold w found there: the residual whose implicit function theorem differentiates a
    thick layer's H_stop (only its derivatives at the solution are evaluated)."""

    options: Options = eqx.field(static=True)

    def __call__(self, s, args):
        theta, params, w = args
        m = n_unknowns(self.options)
        return implicit_extended(w, jnp.exp(s), params, self.options)[2 * m] - theta


class _Anchor(eqx.Module):
    """Loop state of `_anchor_fold`: the single-shooting fold u = (x, theta) at H."""

    k: jax.Array  # tries made
    H: jax.Array
    u: jax.Array
    ok: jax.Array
    found: jax.Array
    result: RESULTS


# `_anchor_fold`: where single shooting's fold fails, try layers 4 and 16 times thinner
ANCHOR_TRIES = 3
ANCHOR_THINNING = 4.0


def anchor_thicknesses(H0) -> list:
    """The thicknesses `_anchor_fold` tries in turn, for the host's own tries (numpy
    floats: each eager jax operation would be a compilation of its own)."""
    return [np.float64(H0 / ANCHOR_THINNING**k) for k in range(ANCHOR_TRIES)]


def _anchor_fold(H0, params, options, theta_below=-jnp.inf) -> _Anchor:
    """The single-shooting fold at thickness H0 from which the fold curve is followed or,
    where its search fails there, at a layer 4 or 16 times thinner (a thinner layer's
    landscape is simpler: at a random draw, (a, b, beta, z0) = (1.0163, 0.16456, 2.1779,
    0.65358), the fold Newton at H = 40 diverged, while the fold at H = 10, followed to 40,
    is the oracle's threshold to 2e-5). `theta_below`: the thinner layers are also tried
    where theta_stop(H0) <= theta_below (`h_stop`'s fold curve must start on the jammed
    side of its angle: see `_thick_h_stop`). No derivatives (apply `implicit_fold`)."""
    H0, params = jax.lax.stop_gradient((H0, params))

    def cond(a: _Anchor):
        usable = a.ok & (a.u[1] > theta_below)
        return ~usable & (a.k < ANCHOR_TRIES)

    def body(a: _Anchor):
        H = H0 / ANCHOR_THINNING**a.k
        u, ok, found, result = solve_fold(H, params, options, "theta")
        # where every try fails, the first one's status is H0's (a thinner layer's
        # `beyond_range`, say, would not be)
        keep = ok | (a.k == 0)
        return _Anchor(
            k=a.k + 1,
            H=H,
            u=u,
            ok=ok,
            found=jnp.where(keep, found, a.found),
            result=RESULTS.where(keep, result, a.result),
        )

    init = _Anchor(
        k=jnp.asarray(0),
        H=H0,
        u=jnp.zeros(2),
        ok=jnp.asarray(False),
        found=jnp.asarray(False),
        result=RESULTS.not_converged,
    )
    return jax.lax.while_loop(cond, body, init)


def _thick_h_stop(theta, params, options, active):
    """H_stop beyond Options.fold_H_switch: the stable branch's fold curve followed by
    multiple shooting from the single-shooting fold at fold_H_switch to the thickness where
    theta_stop falls to theta (`thickness_at`). Returns (x, H, converged, beyond,
    determined, w): `determined` where theta_stop's own error moves H by less than
    `THRESHOLD_RTOL` (near theta_c it is flat, and H_stop is not determined that well).

    Single shooting's sweep sought no stable state beyond fold_H_switch; where it missed
    a narrow pair just above a fold thinner than fold_H_switch, theta_stop(fold_H_switch)
    < theta, and the fold curve starts from a thinner anchor (`_anchor_fold`'s
    `theta_below`), below the answer."""
    theta_, params_ = jax.lax.stop_gradient((theta, params))
    H0 = jnp.asarray(options.fold_H_switch, dtype=float)
    a = _anchor_fold(H0, params_, options, theta_below=theta_)
    return _thick_h_stop_from(theta, a.u, a.H, a.ok, params, options, active)


def _thick_h_stop_from(theta, u_a, H_a, ok_a, params, options, active):
    """`_thick_h_stop` from its anchor, the single-shooting fold u_a = (x, theta) at H_a
    (converged where `ok_a`); `w`, the fold's multiple-shooting unknowns at H, is what
    the tangent rule of a concrete call takes (`_h_stop_curve_at`)."""
    theta_, params_ = jax.lax.stop_gradient((theta, params))
    w_a = fold_start(u_a[0], u_a[1], H_a, params_, options)
    # (`active`: under vmap both branches of the caller's `cond` run; an inactive lane's
    # search stops at once)
    w, H, converged, beyond, spread = thickness_at(theta_, w_a, H_a, params_, options, active)
    ok = ok_a & converged
    x, H = _on_the_curve_at(w, jnp.log(H), ok, theta, params, options)
    return x, H, ok, beyond & ok_a, spread <= THRESHOLD_RTOL, w


def _on_the_curve_at(w, s, ok, theta, params, options):
    """(x, H) of the fold curve's point w at log H = s where theta_stop = theta, with the
    implicit function theorem's derivatives: in log H on theta_stop(H) = theta
    (`_FoldCurveAngle`), in x on the extended fold system at w."""
    s = implicit_solution(s, ok, _FoldCurveAngle(options), (theta, params, w))
    return implicit_extended(w, jnp.exp(s), params, options)[0], jnp.exp(s)


def _h_stop(theta_deg, params, options, stage="both"):
    """The Threshold at an angle. `stage` (static) says what the program computes:
    "single", single shooting's search alone (the program a concrete call runs first);
    "curve", the fold curve alone (a concrete call's second program, where the first left
    the fold to it: single shooting's search is neither compiled nor run again there);
    "both", single shooting and, where it leaves the fold to the curve, the curve (one
    program for every value, under the caller's jit, vmap or grad)."""
    valid = inputs_valid(jnp.asarray(1.0), theta_deg, params)
    _, theta_deg, params = safe_inputs(valid, jnp.asarray(1.0), theta_deg, params)
    theta = jnp.deg2rad(theta_deg)
    below_inf = theta <= theta_inf_rad(params)
    has_curve = options.fold_H_switch < options.H_max  # static
    if stage == "curve":  # static
        return _on_fold_curve(theta, params, options, valid & ~below_inf, below_inf, valid)[0]
    # single shooting up to fold_H_switch (no search where no layer flows). Where the fold
    # curve exists, any fold beyond fold_H_switch is its (in this program or in the
    # "curve" program that a concrete call runs next), so the sweep ends at the first
    # grid value above it ...
    u, ok, found, result = solve_fold(
        theta,
        params,
        options,
        "H",
        active=valid & ~below_inf,
        H_last=options.fold_H_switch if has_curve else None,
    )
    out = _finish(u, ok, found, result, jnp.exp(u[1]), theta, below_inf, valid)
    if stage == "both" and has_curve:  # static: the fold curve beyond
        # the fold curve where single shooting failed or answered beyond fold_H_switch
        thick = (~ok | (u[1] > jnp.log(options.fold_H_switch))) & ~below_inf & valid
        out = jax.lax.cond(
            thick,
            lambda: _on_fold_curve(theta, params, options, thick, below_inf, valid)[0],
            lambda: out,
        )
    return out


def _on_fold_curve(theta, params, options, active, below_inf, valid, anchor=None):
    """The Threshold of a thick layer (`_thick_h_stop`, or `_thick_h_stop_from` a known
    `anchor` (u_a, H_a)), with its status, and the fold's multiple-shooting unknowns."""
    if anchor is None:
        x, H, ok, beyond, determined, w = _thick_h_stop(theta, params, options, active)
    else:
        u_a, H_a = anchor
        yes = jnp.asarray(True)
        x, H, ok, beyond, determined, w = _thick_h_stop_from(
            theta, u_a, H_a, yes, params, options, active
        )
    result = RESULTS.where(
        ok,
        RESULTS.where(determined, RESULTS.successful, RESULTS.ill_conditioned),
        RESULTS.where(beyond, RESULTS.beyond_range, RESULTS.not_converged),
    )
    u = jnp.stack([x, jnp.log(H)])
    return _finish(u, ok, ~beyond, result, H, theta, below_inf, valid), w


def _fold_chain(u_a, H_a, H, params, options):
    """The single-shooting fold u_a = (x, theta) at H_a continued by multiple shooting
    through each of the ascending thicknesses H >= H_a in turn, each link starting from the
    previous one's fold (`continue_fold`; a link of zero length costs nothing). Returns
    ((x, theta) per thickness, converged per thickness, the folds' multiple-shooting
    unknowns w), with the implicit function theorem's derivatives at each fold."""
    u_a, H_a, H_, params_ = jax.lax.stop_gradient((u_a, H_a, H, params))
    w_a = fold_start(u_a[0], u_a[1], H_a, params_, options)

    def link(carry, H_next):
        w, H_prev, ok_prev = carry
        # from a thick layer's fold the bulk rescaling predicts well: start with long steps
        growth = jnp.where(H_prev > H_a, options.ms_growth, options.ms_first_growth)
        w_new, ok_new, _ = continue_fold(w, H_prev, H_next, params_, options, growth)
        ok_new = ok_prev & ok_new
        return (w_new, H_next, ok_new), (w_new, ok_new)

    init = (w_a, H_a, jnp.asarray(True))
    _, (ws, oks) = jax.lax.scan(link, init, H_)
    return _folds_of(ws, H, params, options), oks, ws


def _folds_of(ws, H, params, options):
    """(x, theta) of the multiple-shooting folds w at the thicknesses H, with the implicit
    function theorem's derivatives at each."""
    ws = jax.vmap(lambda w, h: implicit_extended(w, h, params, options))(ws, H)
    m = n_unknowns(options)
    return jnp.stack([ws[:, 0], ws[:, 2 * m]], axis=1)


# thicknesses at which theta_stop is solved for theta_c by default
THETA_C_H = (250.0, 500.0, 1000.0)
# theta_stop is solved on a chain of ascending thicknesses; theta_stop(H) alone is the chain
# (H, H, H) of theta_c's default length, so that it and theta_c share one stored program
# (each cost ~50 s of compilation)
_CHAIN = len(THETA_C_H)


def _theta_stop(H, params, options, thick_path=True):
    """theta_stop at each of the ascending thicknesses H (shape (n,)): the Threshold of
    each, stacked. Single shooting at min(H[0], fold_H_switch) (or at a thinner layer where
    it fails there, `_anchor_fold`), then continuation in H along the fold curve by
    multiple shooting through the thicker H in turn (`_fold_chain`)."""
    if thick_path == "walk":  # static: the last resort of a thin layer
        return _theta_stop_by_walk(H, params, options)
    valid = jnp.all(inputs_valid(H, jnp.asarray(45.0), params))
    H, _, params = safe_inputs(valid, H, jnp.asarray(45.0), params)
    n = H.shape[0]
    if not thick_path:  # static: H <= fold_H_switch is known (no MS compiled); H[0] alone
        u, ok, found, result = solve_fold(H[0], params, options, "theta")
        u_ms, ok_ms, thick = jnp.broadcast_to(u, (n, 2)), jnp.full(n, True), jnp.full(n, False)
        return _stacked(u, ok, found, result, u_ms, ok_ms, thick, H, valid)
    H0 = jnp.minimum(H[0], options.fold_H_switch)
    a = _anchor_fold(H0, params, options)
    # H0 itself where the first try held (the loop carries no derivative w.r.t. H)
    H_a = jnp.where(a.k == 1, H0, a.H)
    u = implicit_fold(a.u, H_a, params, options, "theta", a.ok)  # the derivatives
    out, _ = _chained(u, a.ok, a.found, a.result, H_a, H, params, options, valid)
    return _born_in_thin_layers(out, H_a, H, params, options)


def _chained(u, ok, found, result, H_a, H, params, options, valid):
    """`_theta_stop` from its anchor, the fold u = (x, theta) at H_a (converged where
    `ok`): the fold followed by multiple shooting through each H > H_a in turn. Returns
    the Threshold and the chain's folds w (zeros where it did not run)."""
    n = H.shape[0]
    thick = H > H_a
    u_ms, ok_ms, ws = jax.lax.cond(
        jnp.any(thick) & ok,
        lambda: _fold_chain(u, H_a, H, params, options),
        lambda: (
            jnp.broadcast_to(u, (n, 2)),
            jnp.full(n, True),
            jnp.zeros((n, 2 * n_unknowns(options) + 1)),
        ),
    )
    return _stacked(u, ok, found, result, u_ms, ok_ms, thick, H, valid), ws


def _births(u, H, probe, params, options):
    """`birth_probes` at each lane's fold u = (x, theta) at the thickness H
    (<= fold_H_switch) where `probe`: (n, 2) booleans, a stable state below the fold and
    the pair's upper root stable above it (False, True where not probed). One lane at a
    time (a `lax.map`: traced once, integrated only where probed). No derivatives."""
    u_, params_ = jax.lax.stop_gradient((jnp.where(probe[:, None], u, 0.0), params))

    def probed(lane):
        u_lane, H_lane, active = lane
        below, above = birth_probes(u_lane, H_lane, params_, options, "theta", active)
        return jnp.stack([below, above | ~active])

    return jax.lax.map(probed, (u_, H, probe))


_births_jit = eqx.filter_jit(_births)
BIRTH_LANES = 4  # folds per call of `births`' stored program (fewer are padded)


def births(u, H, probe, params, options) -> tuple[np.ndarray, np.ndarray]:
    """`_births` on concrete values, through one stored program for any number of folds
    (lanes of `BIRTH_LANES`): (a stable state below each fold, the pair's upper root stable
    above it). Single shooting's probes are kernels that the programs of multiple shooting
    and of the walk along the fold curve do not hold (in the chain's program they doubled
    its compilation, 6.5 -> 14 s): a program of their own, run where a fold found by
    continuation must be checked."""
    u, H, probe = np.asarray(u, float), np.asarray(H, float), np.asarray(probe, bool)
    out, probed = np.tile([False, True], (H.shape[0], 1)), np.flatnonzero(probe)
    for k in range(0, probed.size, BIRTH_LANES):
        lanes = probed[k : k + BIRTH_LANES]
        pad = BIRTH_LANES - lanes.size
        args = (
            np.concatenate([u[lanes], np.zeros((pad, 2))]),
            np.concatenate([H[lanes], np.full(pad, H[lanes[-1]])]),
            np.concatenate([probe[lanes], np.zeros(pad, bool)]),
            params,
        )
        verdicts = programs.run("fold_births", _births, _births_jit, args, (options,))
        out[lanes] = np.asarray(verdicts)[: lanes.size]
    return out[:, 0], out[:, 1]


def prefetch_births(params, options):
    """Start compiling `births`' stored program (`programs.prefetch`)."""
    n = BIRTH_LANES
    args = (np.zeros((n, 2)), np.zeros(n), np.zeros(n, bool), params)
    programs.prefetch("fold_births", _births, args, (options,))


def _refused(out: Threshold, refused) -> Threshold:
    """`out` with the lanes `refused` `not_converged` (NaN angle and tH)."""
    return Threshold(
        H_stop=out.H_stop,
        theta_stop_deg=jnp.where(refused, jnp.nan, out.theta_stop_deg),
        tH=jnp.where(refused, jnp.nan, out.tH),
        result=jax.vmap(lambda r, no: RESULTS.where(no, RESULTS.not_converged, r))(
            out.result, refused
        ),
    )


def _born_in_thin_layers(out: Threshold, H_a, H, params, options) -> Threshold:
    """`out` (theta_stop at the thicknesses H, chained from a fold at H_a) with each
    successful fold at H_a < H <= fold_H_switch probed as the birth of a stable state
    (`_births`), `not_converged` where it is not. Such a chain is theta_stop's rescue
    where the search in the thin layer failed, and its end can be another pair's birth, as
    the walk's can: at a = 1, b = 0.736, beta = 3.65, alpha0 = 0.0075, z0 = 0.736 the chain
    from H = 5 gave theta_stop(20) = 43.328 deg with a stable state of another pair 1e-5
    below it. (Beyond fold_H_switch `continue_fold` checks each step instead.) Traced (the
    one program of `_theta_stop`); `born_in_thin_layers` on concrete values."""
    probe = (out.result == RESULTS.successful) & (H > H_a) & (H <= options.fold_H_switch)
    u = jnp.stack([jnp.log(out.tH), jnp.deg2rad(out.theta_stop_deg)], axis=-1)
    verdicts = _births(u, H, probe, params, options)
    return _refused(out, probe & (verdicts[:, 0] | ~verdicts[:, 1]))


def born_in_thin_layers(out: Threshold, H_a, H, params, options) -> Threshold:
    """`_born_in_thin_layers` on concrete values: the probes by `births`' stored program,
    the rest in numpy (no eager jax operation: each would be a compilation)."""
    H = np.asarray(H, float)
    successful = np.asarray(out.result._value) == RESULTS.successful._value
    probe = successful & (H > H_a) & (H <= options.fold_H_switch)
    if not probe.any():
        return out
    u = np.stack([np.log(np.asarray(out.tH)), np.deg2rad(np.asarray(out.theta_stop_deg))], -1)
    stable_below, upper_stable = births(u, H, probe, params, options)
    refused = probe & (stable_below | ~upper_stable)
    values = np.where(refused, RESULTS.not_converged._value, np.asarray(out.result._value))
    nan_where = lambda a: jnp.asarray(np.where(refused, np.nan, np.asarray(a)))  # noqa: E731
    return Threshold(
        H_stop=out.H_stop,
        theta_stop_deg=nan_where(out.theta_stop_deg),
        tH=nan_where(out.tH),
        result=eqx.tree_at(lambda e: e._value, out.result, jnp.asarray(values)),
    )


def _stacked(u, ok, found, result, u_ms, ok_ms, thick, H, valid):
    """The Threshold at each thickness: the anchor's fold u where not `thick`, else the
    chain's u_ms (`not_converged` where the chain broke off before it: not `ok_ms`)."""

    def finish(u_ms_, ok_ms_, thick_, H_):
        u_ = jnp.where(thick_, u_ms_, u)
        result_ = RESULTS.where(thick_ & ok & ~ok_ms_, RESULTS.not_converged, result)
        return _finish(u_, ok & ok_ms_, found, result_, H_, u_[1], jnp.asarray(False), valid)

    out = jax.vmap(finish)(u_ms, ok_ms, thick, H)
    return eqx.tree_at(lambda t: t.H_stop, out, jnp.where(valid, H, jnp.nan))


def _theta_stop_from_anchor(u_a, H_a, H, params, options):
    """theta_stop at the ascending thicknesses H > H_a from a known single-shooting fold
    u_a = (x, theta) at H_a (converged: a successful theta_stop(H_a)): `_theta_stop`'s
    multiple-shooting part alone, its own stored program: the Threshold at each H and the
    chain's folds w. Computed, not differentiated (the caller's values are concrete)."""
    valid = jnp.all(inputs_valid(H, jnp.asarray(45.0), params))
    H, _, params = safe_inputs(valid, H, jnp.asarray(45.0), params)
    yes = jnp.asarray(True)
    return _chained(u_a, yes, yes, RESULTS.successful, H_a, H, params, options, valid)


_from_anchor_jit = eqx.filter_jit(_theta_stop_from_anchor)


def _run_theta_stop(args, static):
    """`_theta_stop(*args, *static)` on concrete values, by stored programs. A thick chain
    (every H > fold_H_switch) is composed here of two programs: single shooting's fold at
    fold_H_switch (the thin layers' own program) and the multiple-shooting chain from it,
    instead of the one program that embeds both (`_theta_stop` with `thick_path` True),
    which costs more than the two together (jax 0.10.2, 2-core CPU: 10 s tracing + 19 s
    compiling, against 5 + 6 s and 5 + 6 s) and all of it again where the thin program is
    compiled anyway (a fresh `jaxchute reproduce`: 135-143 s -> 88-92 s with h_stop's
    composed the same way; a fresh fit 59-76 s -> 43-54 s). Where the thin search fails
    at fold_H_switch, layers 4 and 16 times thinner are tried, as the one program does
    (`_anchor_of`; the fitted parameter sets of fits/README need it), and where every try
    fails the answer is the one program's: the first try's status. Answers identical to
    the one program's (to the last bit at both fitted sets, measured 2026-12-18).

    Returns the Threshold and, for a thick chain whose every thickness lies beyond its
    anchor, the point at which `_theta_stop_chain_at` differentiates it (the Threshold
    and the chain's folds w); None otherwise."""
    H, params = args
    options, thick_path = static
    if thick_path is not True:
        return programs.run("theta_stop", _theta_stop, _theta_stop_jit, args, static), None
    H0 = min(float(np.asarray(H)[0]), options.fold_H_switch)
    _chain_point_like(args, static)
    anchor, first = _anchor_of(H0, params, options)
    if anchor is not None:
        out, ws = _chain_from_anchor(*anchor, H, params, options)
        H_ = np.asarray(H)
        if np.any((H_ > anchor[1]) & (H_ <= options.fold_H_switch)):  # a thin layer's rescue
            out = born_in_thin_layers(out, anchor[1], H, params, options)
        return out, ((out, ws) if np.all(H_ > anchor[1]) else None)
    # every try failed: the one program's answer, the first try's status at every H
    valid = int(np.asarray(first.result._value)[0]) != int(RESULTS.invalid_input._value)
    H_stop = jnp.asarray(np.where(valid, np.asarray(H), np.nan))  # (a transfer, no compilation)
    return eqx.tree_at(lambda t: t.H_stop, first, H_stop), None


def _theta_stop_value(args, static) -> Threshold:
    """`_run_theta_stop`'s Threshold alone (a concrete call, not differentiated)."""
    return _run_theta_stop(args, static)[0]


def _chain_from_anchor(u_a, H_a, H, params, options):
    """`_theta_stop_from_anchor` through its stored program (concrete values): the
    Threshold at each H and the chain's folds w."""
    args = (u_a, np.float64(H_a), H, params)
    name = "theta_stop_from_anchor"
    return programs.run(name, _theta_stop_from_anchor, _from_anchor_jit, args, (options,))


def theta_stop_from_anchor(u_a, H_a, H, params, options) -> Threshold:
    """`_theta_stop_from_anchor`'s Threshold, through its stored program (concrete
    values)."""
    return _chain_from_anchor(u_a, H_a, H, params, options)[0]


def prefetch_theta_stop_from_anchor(u_a, H, params, options):
    """Start compiling `theta_stop_from_anchor`'s stored program for arguments of these
    shapes (`programs.prefetch`); the shapes of its output, or None."""
    args = (u_a, np.float64(0.0), H, params)
    name = "theta_stop_from_anchor"
    return programs.prefetch(name, _theta_stop_from_anchor, args, (options,))


def _chain_point_like(args, static):
    """Start compiling the programs of a thick chain's value, as `_run_theta_stop` does
    (its anchor's first, which runs first); the shapes of `_theta_stop_chain_at`'s point
    (those of the chain's program output), or None."""
    H, params = args
    options = static[0]
    _prefetch_anchor(min(float(np.asarray(H)[0]), options.fold_H_switch), params, options)
    return prefetch_theta_stop_from_anchor(np.zeros(2), H, params, options)


_WALK_FROM = 8.0  # theta_stop's last resort walks the fold curve from a layer this much thinner


def _theta_stop_by_walk(H, params, options):
    """theta_stop at H[0] (<= fold_H_switch) as the end of the fold curve walked from a layer
    `_WALK_FROM` times thinner (`_fold_walk`): theta_stop's last resort where the bracketing
    search at H[0] fails, and so does the rescue by multiple shooting from a thinner layer
    (where the fold's tH falls towards the root scan's lower end, 1e-10). The answer counts
    only if every point of the walk is a birth fold (no cusp or turning point on the way)
    and its end is the birth of a stable state (`_folds.born_here`)."""
    valid = jnp.all(inputs_valid(H, jnp.asarray(45.0), params))
    H, _, params = safe_inputs(valid, H, jnp.asarray(45.0), params)
    H_start = H[0] / _WALK_FROM
    u0, ok0, found, result0 = solve_fold(H_start, params, options, "theta")
    u0 = jnp.where(ok0, u0, 0.0)
    w = walk(u0[0], H_start, u0[1], H[0], params, options, active=ok0)
    walked = jnp.arange(w.v.shape[0]) < w.n
    births = jnp.all(jnp.where(walked, is_birth(w.watch), True))
    ok = ok0 & w.reached_end & ~w.failed & births
    last = w.v[w.n - 1]
    u = jnp.where(ok, jnp.stack([last[0], THETA_SCALE * last[2]]), 0.0)
    # a birth fold at every point of the walk can still be another pair's: a stable state
    # may exist below it
    ok = ok & born_here(u, H[0], params, options, "theta", active=ok)
    u = jnp.where(ok, u, 0.0)
    u = implicit_fold(u, H[0], params, options, "theta", ok)
    result = RESULTS.where(
        ok0, RESULTS.where(ok, RESULTS.successful, RESULTS.not_converged), result0
    )

    def finish(H_):
        return _finish(u, ok, found, result, H_, u[1], jnp.asarray(False), valid)

    out = jax.vmap(finish)(H)
    return eqx.tree_at(lambda t: t.H_stop, out, jnp.where(valid, H, jnp.nan))


def _fold_of(out: Threshold, y, ok):
    """The fold's unknowns (x, y) as `_finish` wrote them into `out`, where `ok`."""
    return jnp.where(ok, jnp.stack([jnp.log(out.tH), y]), 0.0)


def _h_stop_at(theta_deg, params, out: Threshold, options, stage):
    """`_h_stop` (single shooting's program, `stage` "single") at its known output `out`:
    the same values where the fold was found, and their derivatives by the implicit
    function theorem at that fold, without the search (a small program; see
    `programs.run_differentiable`). The flags are read back from `out`: `_finish` writes a
    finite theta_stop_deg exactly where the fold converged."""
    valid = inputs_valid(jnp.asarray(1.0), theta_deg, params)
    _, theta_deg, params = safe_inputs(valid, jnp.asarray(1.0), theta_deg, params)
    theta = jnp.deg2rad(theta_deg)
    below_inf = theta <= theta_inf_rad(params)
    ok = valid & jnp.isfinite(out.theta_stop_deg)
    at_fold = ok & ~below_inf
    u = implicit_fold(
        _fold_of(out, jnp.log(out.H_stop), at_fold), theta, params, options, "H", at_fold
    )
    found = out.result != RESULTS.beyond_range
    return _finish(u, ok, found, out.result, jnp.exp(u[1]), theta, below_inf, valid)


def _theta_stop_chain_at(H, params, point, options, thick_path):
    """`_theta_stop` of a thick chain (`thick_path` True, every H beyond the anchor) at
    its known solution `point` = (the Threshold, the chain's folds w): the same values
    where each fold converged, and their derivatives by the implicit function theorem on
    the extended fold system at each w, without the anchor's search or the continuation (a
    small program beside the "-jacobian" one, which traces both: see
    `programs.run_differentiable`). The flags are read back from the Threshold: a finite
    theta_stop_deg exactly where the fold converged (and, in a thin layer's rescue, was
    the birth of a stable state)."""
    out, ws = point
    valid = jnp.all(inputs_valid(H, jnp.asarray(45.0), params))
    H, _, params = safe_inputs(valid, H, jnp.asarray(45.0), params)
    ok = valid & jnp.isfinite(out.theta_stop_deg)
    # (a lane that failed: any converged lane's fold, its derivatives discarded below)
    ws = jnp.where(ok[:, None], ws, ws[jnp.argmax(ok)])
    u = _folds_of(ws, H, params, options)

    def finish(u_, ok_, result_, H_):
        return _finish(u_, ok_, ok_, result_, H_, u_[1], jnp.asarray(False), valid)

    out_ = jax.vmap(finish)(u, ok, out.result, H)
    return eqx.tree_at(lambda t: t.H_stop, out_, jnp.where(valid, H, jnp.nan))


def _theta_stop_at(H, params, out: Threshold, options, thick_path):
    """`_theta_stop` (single shooting's program, `thick_path` False: the fold at H[0] in
    every lane) at its known output `out`, as `_h_stop_at`."""
    valid = jnp.all(inputs_valid(H, jnp.asarray(45.0), params))
    H, _, params = safe_inputs(valid, H, jnp.asarray(45.0), params)
    first = jax.tree_util.tree_map(lambda a: a[0], out)
    ok = valid & jnp.isfinite(first.theta_stop_deg)
    u = _fold_of(first, jnp.deg2rad(first.theta_stop_deg), ok)
    u = implicit_fold(u, H[0], params, options, "theta", ok)
    found = first.result != RESULTS.beyond_range

    def finish(H_):
        return _finish(u, ok, found, first.result, H_, u[1], jnp.asarray(False), valid)

    out = jax.vmap(finish)(H)
    return eqx.tree_at(lambda t: t.H_stop, out, jnp.where(valid, H, jnp.nan))


def _h_stop_curve_at(theta_deg, params, point, options, stage):
    """`_h_stop` of a thick layer (`stage` "curve") at its known solution `point` = (the
    Threshold, the fold's multiple-shooting unknowns w at H_stop), as `_theta_stop_chain_at`:
    the implicit function theorem on theta_stop(H) = theta along the fold curve
    (`_FoldCurveAngle`) and on the extended fold system at w."""
    out, w = point
    valid = inputs_valid(jnp.asarray(1.0), theta_deg, params)
    _, theta_deg, params = safe_inputs(valid, jnp.asarray(1.0), theta_deg, params)
    theta = jnp.deg2rad(theta_deg)
    below_inf = theta <= theta_inf_rad(params)
    ok = valid & ~below_inf & jnp.isfinite(out.theta_stop_deg)
    x, H = _on_the_curve_at(w, jnp.where(ok, jnp.log(out.H_stop), 0.0), ok, theta, params, options)
    found = out.result != RESULTS.beyond_range
    u = jnp.stack([x, jnp.log(H)])
    return _finish(u, ok, found, out.result, H, theta, below_inf, valid)


_h_stop_jit = eqx.filter_jit(_h_stop)
_theta_stop_jit = eqx.filter_jit(_theta_stop)


def _h_stop_from_anchor(theta_deg, u_a, H_a, params, options):
    """`_h_stop`'s "curve" stage from a known single-shooting fold u_a = (x, theta) at
    H_a (a successful theta_stop(H_a) above theta): the fold curve's part alone, its own
    stored program (see `_run_theta_stop`)."""
    valid = inputs_valid(jnp.asarray(1.0), theta_deg, params)
    _, theta_deg, params = safe_inputs(valid, jnp.asarray(1.0), theta_deg, params)
    theta = jnp.deg2rad(theta_deg)
    below_inf = theta <= theta_inf_rad(params)
    active = valid & ~below_inf
    return _on_fold_curve(theta, params, options, active, below_inf, valid, (u_a, H_a))


_h_stop_from_anchor_jit = eqx.filter_jit(_h_stop_from_anchor)


def _anchor_program(H_a, params, options):
    """The thin layers' theta_stop program at H_a: (name, function, arguments, static)."""
    return "theta_stop", _theta_stop, (np.full(_CHAIN, H_a), params), (options, False)


def _prefetch_anchor(H0, params, options):
    """Start compiling `_anchor_of`'s program (`programs.prefetch`), to compile beside the
    program that continues from the anchor."""
    name, fn, args, static = _anchor_program(H0, params, options)
    programs.prefetch(name, fn, args, static)


def _anchor_of(H0, params, options, theta_below_deg=-np.inf):
    """`_anchor_fold` on concrete values, each try by the thin layers' theta_stop program
    (H traced: one program for every try): ((u_a, H_a), the first try's output), or (None,
    the first try's output) where every try fails."""
    first = None
    for H_a in anchor_thicknesses(H0):
        name, fn, args, static = _anchor_program(H_a, params, options)
        out = programs.run(name, fn, _theta_stop_jit, args, static)
        first = out if first is None else first
        ok = int(np.asarray(out.result._value)[0]) == int(RESULTS.successful._value)
        tH, theta_deg = np.asarray(out.tH)[0], np.asarray(out.theta_stop_deg)[0]
        if ok and theta_deg > theta_below_deg:
            return (np.array([np.log(tH), np.deg2rad(theta_deg)]), H_a), first
    return None, first


def _run_h_stop(args, static):
    """`_h_stop(*args, *static)` on concrete values, by stored programs: the "curve" stage
    composed of the thin layers' theta_stop program at fold_H_switch and the fold curve
    from there (`_h_stop_from_anchor`), as `_run_theta_stop` composes theta_stop's chain
    (measured in a fresh `jaxchute reproduce`: the "curve" program 28 s, the composed
    one's own 11 s after the thin program). The anchor is tried at layers 4 and 16 times
    thinner where the fold at fold_H_switch fails or lies at or below theta (a missed
    narrow pair: `_thick_h_stop`); where every try fails, the one program decides.
    Returns the Threshold and, from the fold curve's program, the point at which
    `_h_stop_curve_at` differentiates it (the Threshold and the fold's unknowns w); None
    otherwise."""
    theta_deg, params = args
    options, stage = static
    if stage == "curve" and options.fold_H_switch < float("inf"):
        fn, jitted = _h_stop_from_anchor, _h_stop_from_anchor_jit
        _curve_point_like(args, static)
        anchor, _ = _anchor_of(options.fold_H_switch, params, options, float(theta_deg))
        if anchor is not None:
            u_a, H_a = anchor
            args_ = (theta_deg, u_a, H_a, params)
            out, w = programs.run("h_stop_from_anchor", fn, jitted, args_, (options,))
            return out, (out, w)
    return programs.run("h_stop", _h_stop, _h_stop_jit, args, static), None


def _curve_point_like(args, static):
    """Start compiling the programs of the fold curve's value, as `_run_h_stop` does (its
    anchor's first, which runs first); the shapes of the fold curve's program output,
    `_h_stop_curve_at`'s point, or None."""
    theta_deg, params = args
    _prefetch_anchor(static[0].fold_H_switch, params, static[0])  # (it runs first)
    like = (theta_deg, np.zeros(2), np.float64(0.0), params)
    return programs.prefetch("h_stop_from_anchor", _h_stop_from_anchor, like, (static[0],))


def _h_stop_value(args, static) -> Threshold:
    """`_run_h_stop`'s Threshold alone (a concrete call, not differentiated)."""
    return _run_h_stop(args, static)[0]


def _check(result, throw, where):
    if throw:
        return raise_if_failed(result, (RESULTS.not_converged, RESULTS.invalid_input), where)
    return result


def h_stop(
    theta_deg: Scalar,
    params: Params = Params(),
    *,
    options: Options = Options(),
    full_output: bool = False,
    throw: bool = True,
) -> ScalarResult | Threshold:
    """H_stop(theta): the smallest thickness at which a linearly stable flowing state exists.

    Solved as the fold (F = 0, dF/dlog tH = 0) of the stable branch by damped Newton, from a
    bracket found by a coarse scan in H with a stability check (never a small-tH fold), and
    accepted only as the birth of a stable state (none 1e-5 below it, the pair's upper root
    stable 1e-5 above; `not_converged` otherwise).
    Where that fold lies beyond `Options.fold_H_switch` (or single shooting finds none),
    the stable branch's fold curve is followed by multiple shooting from theta_stop at
    fold_H_switch to the thickness where theta_stop equals theta (a second compiled
    program, run only for such angles), up to `Options.H_max`.

    **Arguments:**

    - `theta_deg`: inclination in degrees, scalar in (0, 90). Traced.
    - `params`: a `jaxchute.Params`.
    - `options`: `jaxchute.Options` (static). `Options.H_max` bounds the search.
    - `full_output`: return a `Threshold` (with `tH` and `result`) instead of the scalar.
    - `throw`: raise when Newton fails (`not_converged`) or the input is invalid. Use
      `throw=False` under `jax.vmap`. (Under `jax.vmap` every lane runs every step of the
      search, its root scans included, until the slowest lane is done: a batch of angles
      costs many times more per angle than `hstop_curve`, which follows the fold from one
      angle to the next. Prefer `hstop_curve` for many angles.)

    **Returns:** H_stop in grain diameters (scalar); `inf` at and below `theta_inf` and where
    no stable state exists for H <= `Options.H_max`. Just above theta_c, where theta_stop(H)
    is too flat for its own accuracy to fix H_stop to 1e-9, the status (`full_output`) is
    `ill_conditioned` and H_stop one thickness of the range allowed; a fold found by single
    shooting whose estimated error exceeds half of 1e-9 (`_folds.fold_error`) is `ill_conditioned`
    too, its value kept (the same for `theta_stop`).

    `jax.grad` w.r.t. theta_deg and every `Params` leaf comes from the implicit function
    theorem on the fold system.
    """
    params = prepare_params(params)
    theta_deg = as_float64(theta_deg)
    check_scalar(theta_deg, "Argument `theta_deg`", "`hstop_curve`, or `jax.vmap` of `h_stop`")
    check_theta(theta_deg)
    args = (theta_deg, params)

    def statics_of(args):  # single shooting's program first, where the values are known
        if options.fold_H_switch >= options.H_max:  # no fold curve
            return ((options, "single"),)
        if not all(is_concrete(x) for x in jax.tree_util.tree_leaves(args)):
            return ((options, "both"),)
        return ((options, "single"), (options, "curve"))

    def accept(out):
        return not _needs_thick(out, options)

    if all(is_concrete(x) for x in jax.tree_util.tree_leaves(args)):
        out = programs.first_accepted(_h_stop_value, args, statics_of(args), accept)[0]
    else:
        out = programs.run_differentiable(
            "h_stop",
            _h_stop,
            _h_stop_jit,
            args,
            statics_of,
            accept,
            {
                (options, "single"): (_h_stop_at, None),
                (options, "curve"): (_h_stop_curve_at, _curve_point_like),
            },
            _run_h_stop,
        )
    out = eqx.tree_at(lambda t: t.result, out, _check(out.result, throw, "h_stop"))
    return out if full_output else out.H_stop


def _needs_thick(out: Threshold, options) -> bool:
    """Whether single shooting left the fold unresolved at a valid angle above theta_inf,
    or found it beyond fold_H_switch, so that the fold curve must be followed (a second
    program)."""
    if not options.fold_H_switch < options.H_max:
        return False
    # (numpy: each eager jax operation would be a compilation in every process)
    result = int(np.asarray(out.result._value))
    unresolved = result in (int(RESULTS.beyond_range._value), int(RESULTS.not_converged._value))
    successful = result == int(RESULTS.successful._value)
    return unresolved or (successful and float(out.H_stop) > options.fold_H_switch)


def theta_stop(
    H: Scalar,
    params: Params = Params(),
    *,
    options: Options = Options(),
    full_output: bool = False,
    throw: bool = True,
) -> ScalarResult | Threshold:
    """theta_stop(H) in degrees: the smallest inclination at which a layer of thickness `H`
    has a linearly stable flowing state (the inverse of `h_stop`). Single shooting up to
    `Options.fold_H_switch`; for a thicker layer, the fold at fold_H_switch followed along
    the fold curve in H by multiple shooting, each step checked to stay on the stable
    branch's fold (see `jaxchute._thick_fold.continue_fold`). Arguments and gradients as in
    `h_stop`."""
    params = prepare_params(params)
    H = as_float64(H)
    check_scalar(
        H, "Argument `H`", "`threshold_curve` (a range of H), or `jax.vmap` of `theta_stop`"
    )
    check_H(H)

    def statics_of(args):  # no multiple shooting compiled for a known thin layer
        thick = may_be_thick(args[0], options, options.fold_H_switch)
        # single shooting failed at a thin layer: the fold followed from a thinner one by
        # multiple shooting, and if that fails too, walked there by single shooting
        rescue = options.fold_H_switch != float("inf") and not thick
        walk = () if thick else ((options, "walk"),)
        return ((options, thick),) + (((options, True),) if rescue else ()) + walk

    def accept(out):
        return int(np.asarray(out.result._value)[0]) != int(RESULTS.not_converged._value)

    args = (jnp.full(_CHAIN, H), params)  # the chain (H, H, H): theta_c's program
    if all(is_concrete(x) for x in jax.tree_util.tree_leaves(args)):
        out = programs.first_accepted(_theta_stop_value, args, statics_of(args), accept)[0]
    else:
        out = programs.run_differentiable(
            "theta_stop",
            _theta_stop,
            _theta_stop_jit,
            args,
            statics_of,
            accept,
            {
                (options, False): (_theta_stop_at, None),
                (options, "walk"): (_theta_stop_at, None),
                (options, True): (_theta_stop_chain_at, _chain_point_like),
            },
            _run_theta_stop,
        )
    out = jax.tree_util.tree_map(lambda a: a[0], out)
    out = eqx.tree_at(lambda t: t.result, out, _check(out.result, throw, "theta_stop"))
    return out if full_output else out.theta_stop_deg


def theta_inf(params: Params = Params()) -> ScalarResult:
    """The bulk bound in degrees: tan(theta_inf)^2 = b/(a max h), h = (1 - alpha)/(alpha g).

    No layer of any thickness flows below it. Differentiable w.r.t. every `Params` leaf.
    """
    return _theta_inf_jit(prepare_params(params))


# jitted: run op by op, its Newton loop and 4001-point search took 0.1 s per call
_theta_inf_jit = eqx.filter_jit(lambda params: jnp.rad2deg(theta_inf_rad(params)))


def _hstop_curve(theta_deg, params, options):
    """Continuation in theta from the steepest angle down (`fold_curve`)."""
    theta = jnp.deg2rad(theta_deg)
    valid = params_valid(params) & jnp.all(jnp.isfinite(theta))
    us, oks, founds, results = fold_curve(theta, params, options, "H")
    us = jax.vmap(lambda u, th: implicit_fold(u, th, params, options, "H"))(us, theta)
    lim = theta_inf_rad(params)
    out = jax.vmap(
        lambda u, ok, found, result, th: _finish(
            u, ok, found, result, jnp.exp(u[1]), th, th <= lim, valid
        )
    )(us, oks, founds, results, theta)
    if options.fold_H_switch < options.H_max:  # static: the fold curve exists
        # Beyond fold_H_switch single shooting's fold may be another branch's (paper's
        # parameters, 20.1 deg after 21 deg: 63.12 where H_stop is 60.36): such an answer
        # is not this program's to give (`hstop_curve` asks `h_stop`, whose fold curve
        # follows the stable branch's fold by multiple shooting)
        out = jax.vmap(lambda t: _unanswered_beyond(t, options.fold_H_switch))(out)
    return out


def _unanswered_beyond(t: Threshold, H_last) -> Threshold:
    """`t` as `not_converged` (NaN) where it answered successfully beyond H_last."""
    thick = (t.result == RESULTS.successful) & (t.H_stop > H_last)
    nan = jnp.asarray(jnp.nan)
    return Threshold(
        H_stop=jnp.where(thick, nan, t.H_stop),
        theta_stop_deg=jnp.where(thick, nan, t.theta_stop_deg),
        tH=jnp.where(thick, nan, t.tH),
        result=RESULTS.where(thick, RESULTS.not_converged, t.result),
    )


def _by_h_stop(out: Threshold, theta_deg, params, options) -> Threshold:
    """`out` (the continuation's answers) where every angle it left `not_converged` is
    `h_stop`'s own answer (single shooting's search, then the fold curve beyond
    fold_H_switch: a second program, compiled only where such an angle occurs)."""
    redo = np.flatnonzero(np.asarray(out.result._value) == RESULTS.not_converged._value)
    if redo.size == 0:
        return out
    H, th, tH = (np.array(x, dtype=float) for x in (out.H_stop, out.theta_stop_deg, out.tH))
    res = np.array(out.result._value)
    for i in redo:
        r = h_stop(float(theta_deg[i]), params, options=options, full_output=True, throw=False)
        H[i], th[i], tH[i], res[i] = r.H_stop, r.theta_stop_deg, r.tH, r.result._value
    result = eqx.tree_at(lambda e: e._value, out.result, jnp.asarray(res))
    return Threshold(jnp.asarray(H), jnp.asarray(th), jnp.asarray(tH), result)


_hstop_curve_jit = eqx.filter_jit(_hstop_curve)


def hstop_curve(
    theta_deg: Angles,
    params: Params = Params(),
    *,
    options: Options = Options(),
    full_output: bool = False,
    throw: bool = True,
) -> CurveResult | Threshold:
    """H_stop at many angles in one jitted call, by continuation (`lax.scan`) from the
    steepest angle, where the fold is easy to find, towards theta_c; a step whose Newton
    fails or jumps branch falls back to the full bracketing search. Single shooting answers
    up to `Options.fold_H_switch`; an angle whose H_stop lies beyond it (or where the
    continuation fails) is answered by `h_stop` (its fold curve, by multiple shooting) on
    concrete inputs, and is `not_converged` (NaN) under `jax.jit` or `jax.vmap` (there
    `throw=True` raises through equinox's runtime error, as `h_stop` does: pass
    `throw=False` to mask on the statuses instead).

    **Arguments:** `theta_deg`, an array of angles in degrees (any shape); others as in
    `h_stop`. **Returns:** an array of H_stop of the same shape (or a `Threshold`).
    """
    params = prepare_params(params)
    theta_deg = as_float64(theta_deg)
    check_theta(theta_deg)
    shape = theta_deg.shape
    args = (theta_deg.ravel(), params)
    out = programs.run("hstop_curve", _hstop_curve, _hstop_curve_jit, args, (options,))
    if all(is_concrete(x) for x in jax.tree_util.tree_leaves(args)):
        out = _by_h_stop(out, np.asarray(args[0]), params, options)
    out = jax.tree_util.tree_map(lambda a: a.reshape(shape), out)
    if throw and not is_concrete(out.result._value):  # under the user's jit or vmap
        out = eqx.tree_at(lambda o: o.result, out, _check(out.result, throw, "hstop_curve"))
    elif throw:
        res = np.asarray(out.result._value)
        bad = np.isin(res, [RESULTS.not_converged._value, RESULTS.invalid_input._value])
        if bad.any():
            raise RuntimeError(
                f"hstop_curve: {int(bad.sum())} angle(s) failed, the first at theta_deg = "
                f"{float(np.asarray(theta_deg)[bad][0]):g}; call with throw=False and "
                "inspect `full_output=True` results"
            )
    return out if full_output else out.H_stop


def theta_stop_chain(H, params, options) -> Threshold:
    """theta_stop at the ascending thicknesses H (each > fold_H_switch), one chain of
    multiple shooting from the fold at fold_H_switch (`_theta_stop`): `theta_c`'s, and
    `threshold_curve`'s beyond fold_H_switch. On concrete values by two stored programs
    (`_run_theta_stop`); under a user's eager `jax.grad` the value by those and its
    Jacobian by `theta_stop`'s stored "-tangent" program of a thick chain
    (`_theta_stop_chain_at`; `theta_stop(H)` is the chain (H, H, H): for theta_c's default
    three thicknesses one program serves both); under `jit` or `vmap` traced as one
    program."""
    args, static = (H, params), (options, True)
    if all(is_concrete(x) for x in jax.tree_util.tree_leaves(args)):
        return _theta_stop_value(args, static)
    return programs.run_differentiable(
        "theta_stop",
        _theta_stop,
        _theta_stop_jit,
        args,
        lambda _: (static,),
        lambda _: True,
        {static: (_theta_stop_chain_at, _chain_point_like)},
        _run_theta_stop,
    )


class ThickLayerLimit(eqx.Module):
    """theta_c = lim theta_stop(H), H -> infinity (see `theta_c`)."""

    theta_c_deg: Float[Array, ""]  # theta_stop at the thickest layer solved, max(H)
    error_deg: Float[Array, ""]  # |theta_stop(H[-1]) - theta_stop(H[-2])|: an error bound
    theta_inf_deg: Float[Array, ""]
    H: Float[Array, " n"]
    theta_stop_deg: Float[Array, " n"]
    result: RESULTS


def theta_c(
    params: Params = Params(),
    *,
    H: Angles = THETA_C_H,
    options: Options = Options(),
) -> ThickLayerLimit:
    """The thick-layer limit theta_c = lim theta_stop(H) as H -> infinity.

    Computed, not assumed equal to `theta_inf`: `theta_stop` at each of the ascending
    thicknesses `H` (default 250, 500, 1000 grain diameters, all > fold_H_switch), i.e. the
    fold of the stable branch found by single shooting at `Options.fold_H_switch` (or at a
    layer 4 or 16 times thinner where that search fails) and continued by
    multiple shooting through the thicknesses in turn (one chain, each thickness starting
    from the previous one's fold).
    `theta_c_deg` is theta_stop at max(H) and `error_deg` the change from the previous
    thickness. For the paper's parameters theta_stop(H) converges exponentially in H (the
    marginal state's deep part becomes bulk-like), so `error_deg` bounds the error; a large
    `error_deg` says the limit is not reached at these thicknesses.
    Differentiable w.r.t. every `Params` leaf (implicit function theorem).
    """
    params = prepare_params(params)
    if is_concrete(H):  # (checked before `as_float64`, whose array is a tracer under jit)
        _check_chain_thicknesses(H, options)
    elif len(jnp.shape(H)) != 1 or jnp.shape(H)[0] < 2:
        raise ValueError(f"Argument `H` must hold at least 2 ascending thicknesses, got {H}")
    H = as_float64(H)
    return thick_layer_limit(theta_stop_chain(H, params, options), H, params)


def _check_chain_thicknesses(H, options):
    """`theta_c`'s `H`, concrete: at least 2 ascending thicknesses beyond fold_H_switch
    (in numpy: each eager jax operation is a compilation)."""
    H_ = np.asarray(H, dtype=float)
    if H_.ndim != 1 or H_.shape[0] < 2 or not np.all(np.diff(H_) > 0):
        raise ValueError(f"Argument `H` must hold at least 2 ascending thicknesses, got {H}")
    if not H_[0] > options.fold_H_switch:
        raise ValueError(
            f"Argument `H` = {H_.tolist()}: every thickness must exceed "
            f"Options.fold_H_switch = {options.fold_H_switch}"
        )
    check_H(H_)


@eqx.filter_jit  # one small compilation; op by op, about 45 (0.7 s in a fresh process)
def thick_layer_limit(out: Threshold, H, params) -> ThickLayerLimit:
    """`theta_c`'s answer from theta_stop at its ascending thicknesses H (`out`)."""
    good = out.result == RESULTS.successful
    th = jnp.where(good, out.theta_stop_deg, jnp.nan)
    ok = jnp.all(good)
    valid = params_valid(params)
    nan = jnp.nan
    return ThickLayerLimit(
        theta_c_deg=jnp.where(ok, th[-1], nan),
        error_deg=jnp.where(ok, jnp.abs(th[-1] - th[-2]), nan),
        theta_inf_deg=jnp.rad2deg(theta_inf_rad(params)),
        H=H,
        theta_stop_deg=th,
        result=RESULTS.where(
            valid,
            RESULTS.where(ok, RESULTS.successful, RESULTS.not_converged),
            RESULTS.invalid_input,
        ),
    )
