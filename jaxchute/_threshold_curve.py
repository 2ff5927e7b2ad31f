r"""The jamming threshold as one curve: the stable branch's fold followed by pseudo-arclength.

`h_stop(theta)` and `theta_stop(H)` each solve the fold system G = (F, dF/dx) = 0
(x = log tH) at one value of theta or of H. Together they describe one curve in
(x, log H, theta), and `threshold_curve` follows that curve itself:

- it starts from `theta_stop` at a thin layer (`H[0]`), where the stable branch's fold is
  unambiguous (the bracketing search of `_folds.solve_fold`);
- it walks the curve in its arclength (`_arclength.trace`; the unknowns x, log H and
  theta / `THETA_SCALE`) up to `Options.fold_H_switch`, by single shooting: the 2x3
  Jacobian of G comes from one integration with the kernel's second variational
  equations (`fold_jacobian` along x, log H and theta);
- beyond `fold_H_switch` the fold is continued in H by multiple shooting, through
  `theta_stop`'s own program (its chain of thicknesses, `_threshold._theta_stop`), so that
  each point there is `theta_stop`'s answer.

Along the walk every point records F_xx, F_logH and F_theta. On the stable branch's birth
fold F_xx < 0 (a maximum of F: the pair is born as F's hump crosses zero), F_logH > 0 and
F_theta > 0 (the pair exists above the fold in H and in theta). Where one of them changes
sign the curve has a feature that a continuation in H or theta alone cannot pass:

- F_xx: a **cusp** (two folds meet; the curve's projection on (H, theta) stops and turns
  back, its tangent along x alone);
- F_logH: a **turning point in theta** (theta_stop(H) has an extremum; beyond it the fold is
  where the stable state dies as H grows: the stable window in H closes);
- F_theta: a **turning point in H** (H_stop(theta) has an extremum).

Since J t = 0 and F_x = 0 on the curve, F_logH t_logH + F_theta t_theta = 0: a sign change of
F_logH comes with one of the tangent's theta component, and of F_theta with its log H
component, which is what the names say. The walk goes on through them; the status
`fold_curve_turns` says that one was found (theta_stop(H) is not single-valued there).

The walk follows one connected fold curve, and theta_stop(H), the birth of the first stable
state, can leave it for another branch's fold curve, born below it. Every birth fold walked
is probed as theta_stop (`_threshold.births`: no stable state 1e-5 below it); where one
is not, its `threshold` flag is False and, on a curve without features, the status
`threshold_elsewhere`.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from . import _programs as programs
from ._fold_walk import THETA_SCALE, Walked, is_birth, walk
from ._inputs import check_H, prepare_params, refuse_traced
from ._options import Options
from ._params import Params
from ._results import RESULTS, raise_if_failed
from ._threshold import (
    births,
    prefetch_births,
    prefetch_theta_stop_from_anchor,
    theta_stop,
    theta_stop_chain,
)

_CHUNK = 3  # thicknesses per call of theta_stop's program (its chain: theta_c's length)


class ThresholdCurve(eqx.Module):
    """The stable branch's fold curve, point by point in the order walked (see
    `threshold_curve`). Flags that describe a feature (`cusp`, `theta_turn`, `H_turn`) are
    set at the first point past it."""

    H: Float[Array, " n"]
    theta_stop_deg: Float[Array, " n"]
    tH: Float[Array, " n"]
    birth: Bool[Array, " n"]  # F_xx < 0, F_logH > 0, F_theta > 0: the stable pair's birth
    # a birth with no stable state 1e-5 below it (probed: `_threshold.births`): theta_stop
    threshold: Bool[Array, " n"]
    cusp: Bool[Array, " n"]  # F_xx changed sign since the previous point
    theta_turn: Bool[Array, " n"]  # theta_stop(H) turned (F_logH changed sign)
    H_turn: Bool[Array, " n"]  # H_stop(theta) turned (F_theta changed sign)
    multiple_shooting: Bool[Array, " n"]  # the point is theta_stop's multiple-shooting fold
    result: RESULTS


_walk_jit = eqx.filter_jit(walk)


def _sign_changes(a):
    """Whether each entry's sign differs from the previous entry's (False for the first)."""
    s = np.sign(a)
    return np.concatenate([[False], s[1:] != s[:-1]])


def _walked_curve(w: Walked) -> ThresholdCurve:
    """The points of the walk, their flags (see the module docstring) and its status."""
    n = int(w.n)
    v, watch = np.asarray(w.v)[:n], np.asarray(w.watch)[:n]
    cusp, theta_turn, H_turn = (_sign_changes(watch[:, i]) for i in range(3))
    turns = cusp.any() | theta_turn.any() | H_turn.any() | bool(w.below_floor)
    finished = (bool(w.reached_end) or bool(w.below_floor)) and not bool(w.failed)
    if not finished:
        result = RESULTS.not_converged
    else:
        result = RESULTS.fold_curve_turns if turns else RESULTS.successful
    return ThresholdCurve(
        H=np.exp(v[:, 1]),
        theta_stop_deg=np.rad2deg(THETA_SCALE * v[:, 2]),
        tH=np.exp(v[:, 0]),
        birth=np.asarray(is_birth(watch)),
        threshold=np.asarray(is_birth(watch)),  # until probed (`_probed`)
        cusp=cusp,
        theta_turn=theta_turn,
        H_turn=H_turn,
        multiple_shooting=np.zeros(n, bool),
        result=result,
    )


def _probed(curve: ThresholdCurve, params, options) -> ThresholdCurve:
    """`curve` (the walk) with each birth fold probed as theta_stop (`births`: no stable
    state 1e-5 below it; the probe above it, of the pair's upper root, fails near a cusp),
    and the status `threshold_elsewhere` where one is not on a curve without features.
    The walk follows one connected fold curve, and theta_stop(H) can leave it for another:
    at a = 7.50, b = 0.408, beta = 4.0, alpha0 = 0.0128, z0 = 1 a branch of states at
    tH ~ 1e-5 (and 1e-8 by H = 40) is born below the walked one from H ~ 25 on, and the
    walk ended at 14.593 deg, `successful`, against theta_stop(40) = 14.489 (the oracle's
    birth too). Near a cusp or a turning point theta_stop(H) is many-valued and the walk's
    births there need not be its lowest (in a swallowtail, beyond the crossing of its
    outer branches): flagged, with the status `fold_curve_turns` already."""
    probe = np.asarray(curve.birth)
    u = np.stack([np.log(curve.tH), np.deg2rad(curve.theta_stop_deg)], axis=-1)
    threshold = probe & ~births(u, curve.H, probe, params, options)[0]
    result = curve.result
    if (probe & ~threshold).any() and result == RESULTS.successful:
        result = RESULTS.threshold_elsewhere
    return eqx.tree_at(lambda c: (c.threshold, c.result), curve, (threshold, result))


def _with_thick(curve: ThresholdCurve, H, theta_deg, tH, ok) -> ThresholdCurve:
    """`curve` followed by multiple shooting's points (birth folds by construction:
    `continue_fold` checks that each is); `not_converged` where the chain broke off."""
    yes = np.ones(H.shape[0], bool)

    def join(a, b):
        return np.concatenate([np.asarray(a), b])

    return ThresholdCurve(
        H=join(curve.H, H),
        theta_stop_deg=join(curve.theta_stop_deg, theta_deg),
        tH=join(curve.tH, tH),
        birth=join(curve.birth, yes),
        threshold=join(curve.threshold, yes),
        cusp=join(curve.cusp, ~yes),
        theta_turn=join(curve.theta_turn, ~yes),
        H_turn=join(curve.H_turn, ~yes),
        multiple_shooting=join(curve.multiple_shooting, yes),
        result=curve.result if ok else RESULTS.not_converged,
    )


def _thick_part(H_from, H_end, n_thick, params, options):
    """theta_stop at n_thick thicknesses geometric from H_from (excluded) to H_end, through
    theta_stop's stored program in chains of `_CHUNK`. Returns (H, theta_deg, tH, ok) up to
    the first failure."""
    Hs = np.geomspace(H_from, H_end, n_thick + 1)[1:]
    out_H, out_th, out_tH = [], [], []
    for i in range(0, n_thick, _CHUNK):
        chunk = jnp.asarray(Hs[i : i + _CHUNK])
        out = theta_stop_chain(chunk, params, options)
        good = np.asarray(out.result._value) == RESULTS.successful._value
        for k in range(chunk.shape[0]):
            if not good[k]:
                return np.array(out_H), np.array(out_th), np.array(out_tH), False
            out_H.append(float(chunk[k]))
            out_th.append(float(out.theta_stop_deg[k]))
            out_tH.append(float(out.tH[k]))
    return np.array(out_H), np.array(out_th), np.array(out_tH), True


def _prefetch(H_first, single_end, H_last, n_thick, params, options):
    """Start compiling the programs that follow a successful start (`programs.prefetch`):
    the walk, the births' probes and, beyond fold_H_switch, the chain of multiple shooting,
    so that they compile side by side."""
    scalar = np.float64(0.0)
    args = (scalar, np.float64(H_first), scalar, np.float64(single_end), params)
    programs.prefetch("threshold_curve", walk, args, (options,))
    prefetch_births(params, options)
    if H_last > single_end:
        H = np.zeros(min(_CHUNK, n_thick))
        prefetch_theta_stop_from_anchor(np.zeros(2), H, params, options)


def _failed_start(result, throw) -> ThresholdCurve:
    """The curve of a start that failed: no point, the start's status."""
    if throw:
        raise_if_failed(result, (RESULTS.not_converged, RESULTS.invalid_input), "threshold_curve")
    empty = jnp.zeros(0)
    no = jnp.zeros(0, bool)
    return ThresholdCurve(empty, empty, empty, no, no, no, no, no, no, result)


def _check_range(H):
    H = np.asarray(H, dtype=float)
    if H.shape != (2,) or not np.all(np.isfinite(H)) or not H[0] < H[1]:
        raise ValueError(
            f"Argument `H` must be (H_first, H_last) with 0 < H_first < H_last, got {H.tolist()}"
        )
    check_H(jnp.asarray(H))
    return float(H[0]), float(H[1])


def threshold_curve(
    params: Params = Params(),
    *,
    H: tuple[float, float] = (2.0, 1000.0),
    n_thick: int = 6,
    options: Options = Options(),
    throw: bool = True,
) -> ThresholdCurve:
    """The jamming threshold theta_stop(H), equivalently H_stop(theta), as one curve from
    the thin layer `H[0]` to `H[1]` grain diameters: the stable branch's fold followed by
    pseudo-arclength continuation (single shooting, up to `Options.fold_H_switch`), then by
    multiple shooting at `n_thick` thicknesses geometric up to `H[1]` (each
    `theta_stop`'s own answer).

    Turning points and cusps do not stop the walk: they are flagged (`cusp`, `theta_turn`,
    `H_turn`; see `jaxchute._threshold_curve`) and the status is then
    `fold_curve_turns`. The walk also ends where the curve turns back below `H[0] / 2`.
    Multiple shooting continues the curve only from a birth fold reached at
    `fold_H_switch`.

    **Returns:** a `ThresholdCurve` (arrays of the points walked, single shooting's first)
    with status `successful` when the curve reached `H[1]` without a feature,
    `fold_curve_turns` when it has one, `threshold_elsewhere` when it has none but a birth
    fold walked is not theta_stop (a stable state of another branch exists below it; the
    `threshold` flag says which, with or without features, and multiple shooting continues
    nothing from a last point that is not), `not_converged` when the
    walk or a multiple-shooting step failed (the points before it are kept), or the
    start's own status. With `throw` a `not_converged` or `invalid_input` curve raises.

    Points are computed, not differentiated: for gradients use `theta_stop` or `h_stop`,
    which agree with this curve. Under `jax.jit`, `jax.vmap` or `jax.grad` it raises
    `TypeError`.
    """
    instead = "for derivatives use jaxchute.theta_stop or jaxchute.h_stop"
    refuse_traced("threshold_curve", instead, params, H)
    params = prepare_params(params)
    H_first, H_last = _check_range(H)
    if not (isinstance(n_thick, int) and n_thick >= 1):
        raise ValueError(f"Argument `n_thick` must be a positive integer, got {n_thick!r}")
    if not H_first < options.fold_H_switch:
        raise ValueError(
            f"Argument `H` = {[H_first, H_last]}: the walk starts by single shooting, so "
            f"H[0] must be below Options.fold_H_switch = {options.fold_H_switch}"
        )
    if options.fold_H_switch == float("inf") and H_last > options.H_switch:
        raise ValueError(
            f"Argument `H` = {[H_first, H_last]}: with Options.fold_H_switch = inf (no "
            "multiple shooting) the walk is single shooting throughout, which thick layers "
            f"defeat: H[1] must be at most Options.H_switch = {options.H_switch}"
        )
    single_end = min(H_last, options.fold_H_switch)
    # the start: theta_stop's own answer (its stored program), where the fold is unambiguous
    start = theta_stop(H_first, params, options=options, full_output=True, throw=False)
    if start.result != RESULTS.successful:
        return _failed_start(start.result, throw)
    _prefetch(H_first, single_end, H_last, n_thick, params, options)
    theta0 = jnp.deg2rad(start.theta_stop_deg)
    args = (jnp.log(start.tH), jnp.asarray(H_first), theta0, jnp.asarray(single_end), params)
    w = programs.run("threshold_curve", walk, _walk_jit, args, (options,))
    curve = _probed(_walked_curve(w), params, options)
    if H_last > single_end:
        if bool(w.reached_end) and bool(curve.threshold[-1]):
            curve = _with_thick(curve, *_thick_part(single_end, H_last, n_thick, params, options))
        elif curve.result == RESULTS.successful:  # not continued to H[1]: never successful
            curve = eqx.tree_at(lambda c: c.result, curve, RESULTS.not_converged)
    if throw:
        failed = (RESULTS.not_converged, RESULTS.invalid_input)
        raise_if_failed(curve.result, failed, "threshold_curve")
    return jax.tree_util.tree_map(jnp.asarray, curve)
