"""Every flowing state at one (H, theta), their stability, and the stable state's profiles."""

import functools as ft

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from . import _missed_states
from . import _multiple_shooting as ms
from . import _programs as programs
from ._brackets import (
    Brackets,
    HumpTop,
    brackets_and_roots,
    brackets_of,
    dips,
    hump_answer,
    hump_iteration,
)
from ._config import as_float64, is_concrete
from ._inputs import check_range, check_scalar, inputs_valid, prepare, safe_inputs
from ._model import density, shear_stress, top_pressure
from ._multiple_shooting import implicit_nodes
from ._options import Options
from ._params import Params
from ._results import RESULTS, raise_if_failed
from ._shooting import (
    implicit_root,
    iterate,
    newton_iteration,
    newton_root,
    scan_residual,
    trajectory,
)
from ._stability import leading_eigenvalue_on_cells, steady_temperature_on_cells
from ._typing import Scalar


class FlowingStates(eqx.Module):
    """All positive roots of the shooting residual at one (H, theta).

    Arrays have length `max_roots`, padded with NaN (False for `stable`) beyond `n_roots`.
    The roots are those the scan of F found (its sign changes, and the pairs at the tops of
    its dips towards zero: `_brackets`), plus a stable state found by the second look at a
    jammed verdict (`_missed_states`; its `residual` is 0 and its `slope` NaN): a narrow
    pair of unstable roots can still be missed, so `n_roots` is a count of the states
    found.
    For H > `Options.H_switch` (multiple shooting) only the stable state is continued:
    `n_roots` is 1 (its state) or 0, `residual` is 0 and `slope` NaN (no single-shooting F),
    and `every_root_sought` says so (False: the unstable states were not sought). It is
    False too where the second look found the stable state: the scan stepped over the fold
    at which it was born with an unstable partner, and the partner, missed with it, is not
    counted (seen at fitted parameters: a pair 1 % wide in tH beside another root in one
    interval of the scan).
    Under `jax.grad` or `jax.jvp`, each `tH` carries its derivative by the implicit function
    theorem at its root; the diagnostics (`max_eigenvalue`, `residual`, `slope`) carry none.
    """

    tH: Float[Array, " max_roots"]  # top temperatures t(H), ascending
    n_roots: Int[Array, ""]
    stable: Bool[Array, " max_roots"]
    max_eigenvalue: Float[Array, " max_roots"]  # largest real part of the linearised spectrum
    residual: Float[Array, " max_roots"]  # F at each root (~0)
    slope: Float[Array, " max_roots"]  # dF/dlog(tH) at each root (conditioning)
    result: RESULTS
    # True: a scan for every root (single shooting); False: the stable state alone
    every_root_sought: Bool[Array, ""]


def _status(valid, failed, all_usable, ill_conditioned, truncated, flowing):
    """The single-shooting status, by precedence: invalid input, a failed integration or
    Newton, an ill-conditioned stable root, more roots than `max_roots`, then flowing or
    jammed."""
    return RESULTS.where(
        ~valid,
        RESULTS.invalid_input,
        RESULTS.where(
            failed,
            RESULTS.where(all_usable, RESULTS.not_converged, RESULTS.integration_failed),
            RESULTS.where(
                ill_conditioned,
                RESULTS.ill_conditioned,
                RESULTS.where(
                    truncated,
                    RESULTS.too_many_roots,
                    RESULTS.where(flowing, RESULTS.successful, RESULTS.jammed),
                ),
            ),
        ),
    )


def _single_shooting_start(H, theta, options: Options, switch=None):
    """Where single shooting solves a layer: at (H, theta) up to `switch` (default
    `Options.H_switch`); a thicker layer at (switch, theta + `Options.ms_theta_lift`),
    whose stable state is continued along a path in (H, theta) to the layer (theta_stop
    falls with H, so a thick layer can flow at angles where the layer of H_switch cannot).
    Returns (thick, H_a, theta_a), angles in radians."""
    switch = options.H_switch if switch is None else switch
    thick = H > switch
    lifted = jnp.minimum(theta + jnp.deg2rad(options.ms_theta_lift), jnp.deg2rad(89.0))
    return thick, jnp.minimum(H, switch), jnp.where(thick, lifted, theta)


def _states_and_nodes(
    H,
    theta_deg,
    params: Params,
    options: Options,
    max_roots: int,
    thick_path: bool = True,
    switch=None,
):
    """`FlowingStates`, the multiple-shooting unknowns of the continued stable state (row 0;
    used when H > H_switch) and whether multiple shooting was used.

    For H > H_switch only the stable state is continued from single shooting at
    (H_switch, theta + ms_theta_lift): `n_roots` is then 1 (flowing) or 0, and the unstable
    states of thick layers are not reported. `switch` (traced; default `Options.H_switch`)
    takes the place of H_switch: the second look (`_missed_states`) continues from
    fold_H_switch with the program that solves thick layers.

    The search carries no derivatives (under `jax.jvp` or `jax.grad` it would carry
    tangents through every loop, and trace them); the tH of every reported state and the
    multiple-shooting unknowns get theirs from the implicit function theorem at the answer.
    The diagnostics (`max_eigenvalue`, `residual`, `slope`) carry none."""
    valid = inputs_valid(H, theta_deg, params)
    H, theta_deg, params = safe_inputs(valid, H, theta_deg, params)
    diff = (H, jnp.deg2rad(theta_deg), params)  # the inputs with their derivatives
    H, theta_deg, params = jax.lax.stop_gradient((H, theta_deg, params))
    theta = jnp.deg2rad(theta_deg)
    thick, H_a, theta_a = _single_shooting_start(H, theta, options, switch)
    scan = scan_residual(H_a, theta_a, params, options)
    # (the padding lanes, beyond the brackets found, are not refined)
    br, roots = brackets_and_roots(scan, H_a, theta_a, params, options, max_roots)
    lane = br.on
    good = lane & roots.converged & roots.reached_bottom & valid
    lam = _spectra(roots.x, good, H_a, theta_a, params, options)
    stable = good & (lam < 0)

    # Compact the good roots to the front, keeping ascending order.
    order = jnp.argsort(jnp.where(good, roots.x, jnp.inf))
    good_sorted = good[order]
    nan = jnp.nan
    fail = jnp.any(lane & ~roots.converged) | ~scan.all_usable()
    result = _status(
        valid,
        fail,
        scan.all_usable(),
        jnp.any(stable & (jnp.abs(roots.slope) > options.max_slope)),
        br.n_found > max_roots,
        jnp.any(stable),
    )
    # the roots' derivatives (a thin layer: H_a = H, theta_a = theta; a thick layer reports
    # the continued state instead)
    x_roots = jax.vmap(lambda x, ok: implicit_root(x, *diff, options, ok & ~thick))(
        roots.x[order], good_sorted
    )
    thin_states = FlowingStates(
        tH=jnp.where(good_sorted, jnp.exp(x_roots), nan),
        n_roots=jnp.sum(good),
        stable=stable[order] & good_sorted,
        max_eigenvalue=jnp.where(good_sorted, lam[order], nan),
        residual=jnp.where(good_sorted, roots.value[order], nan),
        slope=jnp.where(good_sorted, roots.slope[order], nan),
        result=result,
        every_root_sought=jnp.asarray(True),
    )
    m = ms.n_unknowns(options)
    if not thick_path:  # static: every H is known to be <= H_switch (no MS compiled)
        return thin_states, jnp.zeros((max_roots, m)), jnp.asarray(False)

    # only the stable state is continued (the largest stable root at the start)
    x = roots.x[jnp.argmax(jnp.where(stable, roots.x, -jnp.inf))]
    active = thick & valid & ~fail & jnp.any(stable)
    u, ok, lam_u = _continued(x, (H_a, theta_a), (H, theta), params, options, active)
    u = implicit_nodes(u, *diff, options, ok & thick)
    first = jnp.arange(max_roots) == 0
    one = first & ok
    thick_states = FlowingStates(
        tH=jnp.where(one, jnp.exp(u[0]), nan),
        n_roots=ok.astype(int),
        stable=one & (lam_u < 0),
        max_eigenvalue=jnp.where(one, lam_u, nan),
        residual=jnp.where(one, 0.0, nan),
        slope=jnp.full(max_roots, nan),
        result=RESULTS.where(
            ~valid | fail,
            result,
            RESULTS.where(ok & (lam_u < 0), RESULTS.successful, RESULTS.jammed),
        ),
        every_root_sought=jnp.asarray(False),
    )
    states = jax.tree_util.tree_map(lambda a, b: jnp.where(thick, a, b), thick_states, thin_states)
    us = jnp.where(first[:, None], u[None, :], 0.0)
    return states, us, thick


def _spectra(x, good, H, theta, params, options: Options):
    """The leading eigenvalue at each root log tH = x where `good` (NaN elsewhere), one
    root after another: a matrix exponential by squaring costs the same for every lane of
    a `vmap`, so a vmapped batch of `max_roots` lanes paid for every padding lane too (here,
    outside the user's `vmap`, `lax.cond` skips them; under it, both branches run as before)."""

    def one(x_, on):
        def spectrum():
            t = steady_temperature_on_cells(x_, H, theta, params, options)
            return leading_eigenvalue_on_cells(t, H, theta, params)

        return jax.lax.cond(on, spectrum, lambda: jnp.asarray(jnp.nan))

    return jax.lax.map(lambda a: one(*a), (x, good))


def _continued(x, start, end, params, options: Options, active, sign_only=False):
    """The single-shooting state log tH = x at `start` = (H_a, theta_a) continued by
    multiple shooting to `end` = (H, theta), and its leading eigenvalue there (with
    `sign_only`, static, its sign alone). Returns (u, converged, eigenvalue); nothing is
    solved where not `active` (a `lax.cond`; under `vmap` an inactive lane's continuation
    stops at once)."""
    (H_a, theta_a), (H, theta) = start, end

    def continued():
        u_a = ms.nodes_from_top(jax.lax.stop_gradient(x), H_a, theta_a, params, options)
        u_a = jnp.where(active, u_a, jnp.nan)
        u, ok = ms.continue_states(u_a, start, end, params, options)
        cells = ms.temperature_on_cells(u, H, theta, params, options)
        lam = leading_eigenvalue_on_cells(cells, H, theta, params, sign_only=sign_only)
        return u, ok & active, lam

    def skipped():
        return jnp.zeros(ms.n_unknowns(options)), jnp.asarray(False), jnp.asarray(jnp.nan)

    return jax.lax.cond(active, continued, skipped)


class _Visit(eqx.Module):
    """`stable_state`'s walk: the hump tops of the scan's dips first, one a pass (`step` <
    `Options.hump_tops`: `tops`, then the `brackets`), then the roots from the largest down
    (`step - hump_tops` is the next root's index). The last root refined (`x` = log tH,
    its `slope`), whether it is `stable`, whether any Newton `failed`."""

    step: jax.Array
    tops: HumpTop
    brackets: Brackets
    stable: jax.Array
    x: jax.Array
    slope: jax.Array
    failed: jax.Array


def stable_state(H, theta_deg, params: Params, options: Options, max_roots: int, thick_path):
    """Only what a phase-diagram point needs: whether a stable state exists, its tH, the
    number of steady states, the status and whether every root was sought.

    The roots are bracketed by the same residual scan as `flowing_states`, but only the
    largest root is refined and its stability computed; smaller roots are visited (in
    descending order, by a `lax.while_loop`) only while no stable one has been found. The
    stable state is the largest root almost everywhere, so a flowing point costs one Newton
    solve and one eigenvalue problem instead of `max_roots` of each. `n_roots` counts the
    brackets of roots (`_brackets.brackets_of`: the sign changes of the continuous
    residual and the pairs at the tops of its dips).

    With `thick_path` (static), a layer thicker than `Options.H_switch` is solved as in
    `flowing_states`: the stable state found so at the single-shooting start is continued by
    multiple shooting; `n_roots` is then 1 (flowing) or 0 and its unstable states are not
    sought.
    """
    valid = inputs_valid(H, theta_deg, params)
    H, theta_deg, params = safe_inputs(valid, H, theta_deg, params)
    theta = jnp.deg2rad(theta_deg)
    if thick_path:
        thick, H_a, theta_a = _single_shooting_start(H, theta, options)
    else:
        thick, H_a, theta_a = jnp.asarray(False), H, theta
    top = _largest_stable_root(H_a, theta_a, params, options, max_roots, valid)
    result = _status(
        valid,
        top.failed,
        top.all_usable,
        top.stable & (jnp.abs(top.slope) > options.max_slope),
        (top.n_change > max_roots) & ~top.stable,  # a stable state among the largest is the answer
        top.stable,
    )
    flowing = top.stable & valid
    tH = jnp.where(flowing, jnp.exp(top.x), jnp.nan)
    n_roots = jnp.where(valid, top.n_change, 0)
    if not thick_path:
        return flowing, tH, n_roots, result, jnp.asarray(True)
    active = thick & flowing & ~top.failed
    start, end = (H_a, theta_a), (H, theta)
    u, ok, lam = _continued(top.x, start, end, params, options, active, sign_only=True)
    thick_flowing = ok & (lam < 0)
    thick_result = RESULTS.where(
        ~valid | top.failed,
        result,
        RESULTS.where(thick_flowing, RESULTS.successful, RESULTS.jammed),
    )
    return (
        jnp.where(thick, thick_flowing, flowing),
        jnp.where(thick, jnp.where(thick_flowing, jnp.exp(u[0]), jnp.nan), tH),
        jnp.where(thick, ok.astype(int), n_roots),
        RESULTS.where(thick, thick_result, result),
        ~thick,
    )


class _TopRoot(eqx.Module):
    """The largest stable root of a layer (`_largest_stable_root`), if any."""

    stable: jax.Array
    x: jax.Array  # log tH of the last root visited
    slope: jax.Array
    failed: jax.Array  # a Newton failed, or the scan could not be evaluated everywhere
    all_usable: jax.Array
    n_change: jax.Array


def _largest_stable_root(H, theta, params, options, max_roots, valid) -> _TopRoot:
    """The roots of the scan visited from the largest down until a stable one is found,
    after the hump tops of its dips (`_brackets.dips`): the tops' regula falsi
    and each root's Newton are one call of `_shooting.iterate`, in one loop (a phase-diagram
    chunk compiles the order-one shot once, not once for each)."""
    scan = scan_residual(H, theta, params, options)
    k = options.hump_tops
    j, dip = dips(scan, k)
    nan, no = jnp.full(k, jnp.nan), jnp.zeros(k, dtype=bool)
    tops = HumpTop(nan, nan, no)
    brackets = brackets_of(scan, j, dip, tops, max_roots)  # (before the tops: shapes)

    def cond(v: _Visit):
        n = jnp.minimum(v.brackets.n_found, max_roots)
        return valid & ((v.step < k) | ((v.step - k < n) & ~v.stable))

    def body(v: _Visit):  # the brackets are descending: the largest root first
        on_top = v.step < k
        h, r = jnp.minimum(v.step, k - 1), jnp.clip(v.step - k, 0, max_roots - 1)
        b = v.brackets
        newton = newton_iteration(b.lo[r], b.hi[r], b.f_lo[r], b.f_hi[r], active=~on_top)
        if k:  # (static: `Options.hump_tops` 0 searches no dip)
            falsi = hump_iteration(scan.x[j[h] - 1], scan.x[j[h] + 1], active=on_top & dip[h])
        else:
            falsi = hump_iteration(0.0, 1.0, active=False)
        s_newton, s_falsi = iterate((newton, falsi), on_top.astype(int), H, theta, params, options)
        top = hump_answer(s_falsi)
        tops = v.tops
        if k:
            tops = jax.tree_util.tree_map(
                lambda a, t: a.at[h].set(jnp.where(on_top, t, a[h])), v.tops, top
            )
        last_top = v.step == k - 1
        brackets = jax.tree_util.tree_map(
            lambda n, o: jnp.where(last_top, n, o), brackets_of(scan, j, dip, tops, max_roots), b
        )
        root = newton_root(s_newton)
        good = ~on_top & root.converged & root.reached_bottom
        lam = jax.lax.cond(
            on_top,
            lambda: jnp.asarray(jnp.inf),
            lambda: _sign_of_spectrum(root.x, H, theta, params, options),
        )
        keep = lambda n, o: jnp.where(on_top, o, n)  # noqa: E731
        return _Visit(
            step=v.step + 1,
            tops=tops,
            brackets=brackets,
            stable=good & (lam < 0),
            x=keep(root.x, v.x),
            slope=keep(root.slope, v.slope),
            failed=v.failed | (~on_top & ~root.converged),
        )

    zero, false = jnp.asarray(0.0), jnp.asarray(False)
    start = _Visit(jnp.asarray(0), tops, brackets, false, zero, zero, false)
    v = jax.lax.while_loop(cond, body, start)
    all_usable = scan.all_usable()
    n_change = v.brackets.n_found
    return _TopRoot(v.stable, v.x, v.slope, v.failed | ~all_usable, all_usable, n_change)


def _sign_of_spectrum(x, H, theta, params, options):
    """The leading eigenvalue at the root log tH = x, where its sign alone is exact."""
    t = steady_temperature_on_cells(x, H, theta, params, options)
    return leading_eigenvalue_on_cells(t, H, theta, params, sign_only=True)


def all_states(H, theta_deg, params, options, max_roots, thick_path=True):
    return _states_and_nodes(H, theta_deg, params, options, max_roots, thick_path)[0]


def _census(H, theta_deg, params, switch, options, max_roots, thick_path):
    """The stored program of `flowing_states`, and the first of concrete `solve`'s two:
    the states, the stable state's multiple-shooting unknowns and whether they were used
    (`_states_and_nodes`, row 0 of the nodes)."""
    states, us, thick = _states_and_nodes(
        H, theta_deg, params, options, max_roots, thick_path, switch
    )
    return states, us[0], thick


def may_be_thick(H, options: Options, switch=None) -> bool:
    """Static: whether the multiple-shooting path must be compiled (H traced, or some
    concrete H above `switch`, default Options.H_switch; never with a switch of inf)."""
    switch = options.H_switch if switch is None else switch
    if switch == float("inf"):
        return False
    if is_concrete(H):
        return bool(np.any(np.asarray(H) > switch))
    return True


_census_jit = eqx.filter_jit(_census)


_FAILED = (
    RESULTS.not_converged,
    RESULTS.integration_failed,
    RESULTS.ill_conditioned,
    RESULTS.too_many_roots,
    RESULTS.beyond_range,
    RESULTS.invalid_input,
)


def _throw_if_failed(result, throw, where):
    if throw:
        return raise_if_failed(result, _FAILED, where)
    return result


def flowing_states(
    H: Scalar,
    theta_deg: Scalar,
    params: Params = Params(),
    *,
    max_roots: int = 8,
    options: Options = Options(),
    throw: bool = True,
) -> FlowingStates:
    """Every steady flowing state at thickness `H` and inclination `theta_deg`.

    The top temperature t(H) is scanned over `options.n_scan` log-spaced values from
    `options.tH_min` to `options.tH_max`; each sign change of the shooting residual is refined
    by bracketed Newton, and each root's linear stability is computed. Where no stable
    state is found (concrete inputs), the verdict gets a second look: checked against
    theta_stop(H), and above it the stable state is sought along its branch (see
    `jaxchute._missed_states`; not found there: `not_converged`). Under `jax.jit`,
    `jax.vmap` or `jax.grad` the scan's verdict stands.

    **Arguments:**

    - `H`: layer thickness in grain diameters, scalar, > 0. Traced: new values never recompile.
    - `theta_deg`: inclination in degrees, scalar, in (0, 90).
    - `params`: a `jaxchute.Params`.
    - `max_roots`: length of the padded outputs (static).
    - `options`: numerical `jaxchute.Options` (static).
    - `throw`: if True, a failed solve (`not_converged`, `integration_failed`,
      `invalid_input`) raises; a jammed point never raises. Use `throw=False` under `jax.vmap`
      and mask on `result`.

    **Returns:** a `FlowingStates`: `tH` (ascending, NaN padded), `n_roots`, `stable`,
    `max_eigenvalue`, `residual`, `result`.

    Derivatives of every `tH` (`jax.grad`, `jax.jacrev`, ...) come from the implicit
    function theorem at each state (see `FlowingStates`); under an eager `jax.grad` the
    value is the plain call's (second look included) and the derivatives a small program
    at its states. A stable state that the second look adds beside a thick layer's
    continued state has no multiple-shooting nodes there: its derivative is NaN.

    Works under `jax.jit` and `jax.vmap` (vmap over H and theta_deg).
    """
    H, theta_deg, params = prepare(H, theta_deg, params, "flowing_states")
    args = (H, theta_deg, params, as_float64(options.H_switch))

    def statics_of(args_):
        return _statics_of(args_[0], options, max_roots)

    if all(is_concrete(x) for x in jax.tree_util.tree_leaves(args)):
        states = _run_census(args, statics_of(args)[0])[0][0]
    else:
        rule = (_census_at, programs.Output(_census_like))
        rules = {(options, max_roots, t): rule for t in (False, True, "multiple")}
        states = programs.run_differentiable(
            "flowing_states", _census, _census_jit, args, statics_of, lambda _: True, rules,
            _run_census,
        )[0]  # fmt: skip
    return eqx.tree_at(
        lambda s: s.result, states, _throw_if_failed(states.result, throw, "flowing_states")
    )


def _second_look(states: FlowingStates, H, theta_deg, params, options):
    """`states` after the second look at a jammed verdict (`_missed_states`), and the
    look (None where it did not run: traced inputs, or not jammed). A stable state found
    along its branch joins the roots in order (the smallest root is dropped where all
    `max_roots` slots are taken); its `residual` is 0 and its `slope` NaN."""
    args = (H, theta_deg, params)
    if not all(is_concrete(x) for x in jax.tree_util.tree_leaves(args)):
        return states, None
    truncated = states.result == RESULTS.too_many_roots
    if not (states.result == RESULTS.jammed or (truncated and not bool(jnp.any(states.stable)))):
        return states, None
    look = _missed_states.second_look(
        np.reshape(np.asarray(H), 1),
        np.reshape(np.asarray(theta_deg), 1),
        params,
        options,
        np.ones(1, bool),
    )
    if look.failed[0]:
        return eqx.tree_at(lambda s: s.result, states, RESULTS.not_converged), look
    if not look.found[0]:
        return states, look
    n, size = int(states.n_roots), states.tH.shape[0]
    rows = [
        (
            float(states.tH[j]),
            bool(states.stable[j]),
            float(states.max_eigenvalue[j]),
            float(states.residual[j]),
            float(states.slope[j]),
        )
        for j in range(n)
    ]
    rows.append((float(look.tH[0]), True, float(look.max_eigenvalue[0]), 0.0, np.nan))
    rows = sorted(rows)[-size:]
    pad = [(np.nan, False, np.nan, np.nan, np.nan)] * (size - len(rows))
    cols = [np.array(c) for c in zip(*(rows + pad))]
    return (
        FlowingStates(
            tH=jnp.asarray(cols[0]),
            n_roots=jnp.asarray(len(rows)),
            stable=jnp.asarray(cols[1]),
            max_eigenvalue=jnp.asarray(cols[2]),
            residual=jnp.asarray(cols[3]),
            slope=jnp.asarray(cols[4]),
            result=RESULTS.too_many_roots if truncated else RESULTS.successful,
            # the scan stepped over the fold that bore this state: its unstable partner
            # was missed with it, and is not counted
            every_root_sought=jnp.asarray(False),
        ),
        look,
    )


class Solution(eqx.Module):
    """The stable flowing state at one (H, theta), with its profiles on `z` (bottom to top).

    `v` is None when solved with `velocity=False`. A jammed point has `flowing=False`,
    `tH = NaN` and the jammed profiles: t = 0, phi = 1, hydrostatic p.
    """

    flowing: Bool[Array, ""]
    tH: Float[Array, ""]
    z: Float[Array, " n_points"]
    t: Float[Array, " n_points"]
    phi: Float[Array, " n_points"]
    p: Float[Array, " n_points"]
    sigma: Float[Array, " n_points"]
    v: Float[Array, " n_points"] | None
    max_eigenvalue: Float[Array, ""]
    states: FlowingStates
    result: RESULTS


class Profiles(eqx.Module):
    """Profiles of one steady state on `z`, ascending from 0 (bottom) to H (top)."""

    z: Float[Array, " n_points"]
    t: Float[Array, " n_points"]
    phi: Float[Array, " n_points"]
    p: Float[Array, " n_points"]
    sigma: Float[Array, " n_points"]
    v: Float[Array, " n_points"] | None


def _profiles(x, H, theta, params, options, n_points, velocity, forward=False):
    """Profiles from log tH = x by single shooting; differentiable in reverse mode through
    diffrax, or with `forward` (static) in any mode by the kernel's variational equations."""
    s = np.linspace(0.0, 1.0, n_points)  # z/H, ascending
    ts, adjoint = 1.0 - s[::-1], dfx.RecursiveCheckpointAdjoint()
    y = trajectory(
        x, H, theta, params, options, ts, velocity=velocity, adjoint=adjoint, variational=forward
    )[::-1]
    w = y[:, 1] * jnp.exp(0.5 * x)
    p = y[:, 0]
    t = w * w
    v = None
    if velocity:
        u = y[:, 3]
        v = u - u[0]
    return Profiles(
        z=s * H, t=t, phi=density(p, t), p=p, sigma=shear_stress(p, theta, params), v=v
    )


def _jammed_profiles(H, theta, params, n_points, velocity):
    z = jnp.linspace(0.0, 1.0, n_points) * H
    p = top_pressure(theta, params) + jnp.cos(theta) * (H - z)
    zeros = jnp.zeros_like(z)
    return Profiles(
        z=z,
        t=zeros,
        phi=jnp.ones_like(z),
        p=p,
        sigma=shear_stress(p, theta, params),
        v=zeros if velocity else None,
    )


def _profiles_of(tH, H, theta_deg, params, options, n_points, velocity, forward=False):
    """Profiles from tH; NaN where an input is invalid (traced: `profiles` checks concrete
    values before), integrated at harmless inputs there, as `_solve` does. (`forward`:
    as in `_profiles`.)"""
    valid = inputs_valid(H, theta_deg, params) & (tH > 0) & jnp.isfinite(tH)
    H, theta_deg, params = safe_inputs(valid, H, theta_deg, params)
    x = jnp.log(jnp.where(valid, tH, 1.0))
    theta = jnp.deg2rad(theta_deg)
    prof = _profiles(x, H, theta, params, options, n_points, velocity, forward=forward)
    return jax.tree_util.tree_map(lambda a: jnp.where(valid, a, jnp.nan), prof)


_profiles_jit = eqx.filter_jit(_profiles_of)


def _profiles_at(tH, H, theta_deg, params, out, options, n_points, velocity):
    """`_profiles_of` at its known output `out` (not used: the integration is the answer),
    differentiated by the kernel's variational equations: the tangent rule of `profiles`,
    a program of one augmented solve beside the value's stored one."""
    return _profiles_of(tH, H, theta_deg, params, options, n_points, velocity, forward=True)


def _ms_profiles_of(u, H, theta_deg, params, options, n_points, velocity):
    """Profiles of the multiple-shooting solution with unknowns `u` (valid inputs)."""
    return _ms_profiles(u, H, jnp.deg2rad(theta_deg), params, options, n_points, velocity)


_ms_profiles_jit = eqx.filter_jit(_ms_profiles_of)


@ft.partial(jax.jit, static_argnums=(3, 4))
def _jammed_profiles_jit(H, theta_deg, params, n_points, velocity, valid):
    """`_solve`'s profiles of a jammed (or, NaN, invalid) point, for concrete `solve`."""
    H, theta_deg, params = safe_inputs(valid, H, theta_deg, params)
    prof = _jammed_profiles(H, jnp.deg2rad(theta_deg), params, n_points, velocity)
    return jax.tree_util.tree_map(lambda a: jnp.where(valid, a, jnp.nan), prof)


def profiles(
    tH: Scalar,
    H: Scalar,
    theta_deg: Scalar,
    params: Params = Params(),
    *,
    n_points: int = 201,
    velocity: bool = True,
    options: Options = Options(),
) -> Profiles:
    """Profiles of the steady state with top temperature `tH` (e.g. any root of
    `flowing_states`), integrated from the top.

    **Arguments:** `tH` (> 0), `H`, `theta_deg`, `params` as in `solve`; `n_points` profile
    points from z = 0 to z = H (static); `velocity` (static) integrates v with v(0) = 0.

    **Returns:** a `Profiles` with `z`, `t`, `phi`, `p`, `sigma`, `v`; NaN for invalid
    traced inputs (under `jax.vmap`, say). The bottom boundary condition is only satisfied
    when `tH` is a root. This is single shooting from the top:
    for layers thicker than `Options.H_switch` it is ill-conditioned (the trajectory blows
    off before the bottom); take thick-layer profiles from `solve`, which uses multiple
    shooting there.

    Differentiable (any mode) w.r.t. `tH`, `H`, `theta_deg` and every `Params` leaf, by the
    kernel's first variational equation along the trajectory.
    """
    H, theta_deg, params = prepare(H, theta_deg, params, "profiles")
    tH = as_float64(tH)
    check_scalar(tH, "Argument `tH`", "`jax.vmap` of `profiles`")
    check_range("Argument `tH`", tH, lambda v: v > 0, "tH > 0")
    args, static = (tH, H, theta_deg, params), (options, n_points, velocity)
    if all(is_concrete(x) for x in jax.tree_util.tree_leaves(args)):
        return programs.run("profiles", _profiles_of, _profiles_jit, args, static)
    return programs.run_differentiable(
        "profiles", _profiles_of, _profiles_jit, args, lambda _: (static,), lambda _: True,
        {static: (_profiles_at, None)},
    )  # fmt: skip


def _ms_profiles(u, H, theta, params, options, n_points, velocity, forward=False):
    s = np.linspace(0.0, 1.0, n_points)  # z/H, ascending
    zetas = 1.0 - s[::-1]
    p, t, u_v = ms.sample(u, zetas, H, theta, params, options, velocity=velocity, forward=forward)
    p, t = p[::-1], t[::-1]
    v = None
    if velocity:
        u_v = u_v[::-1]
        v = u_v - u_v[0]
    return Profiles(
        z=s * H, t=t, phi=density(p, t), p=p, sigma=shear_stress(p, theta, params), v=v
    )


def _solution(prof, **rest) -> Solution:
    """A `Solution` with the profiles of `prof` (a `Profiles` or a `Solution`)."""
    fields = ("z", "t", "phi", "p", "sigma", "v")
    return Solution(**{f: getattr(prof, f) for f in fields}, **rest)


class _Nodes(eqx.Module):
    """Beside a `Solution`: the multiple-shooting unknowns `u` of its stable state and
    whether its profiles came from them (`multiple`; False: single shooting from its tH,
    u zero). `solve`'s derivatives are taken there (`_solve_at`)."""

    u: Float[Array, " m"]
    multiple: Bool[Array, ""]


def _solve(H, theta_deg, params, switch, options, max_roots, n_points, velocity, thick_path=True):
    """The `Solution` at (H, theta_deg) and its `_Nodes`."""
    thick_path = bool(thick_path)  # ("multiple": a configuration of `_solve_at`'s)
    # the census sees the inputs as given: it substitutes safe ones itself and reports an
    # invalid lane as `invalid_input`, with no state (given the safe inputs, it would find
    # their states and call them successful)
    states, us, thick = _states_and_nodes(
        H, theta_deg, params, options, max_roots, thick_path, switch
    )
    valid = inputs_valid(H, theta_deg, params)
    # an invalid lane integrates harmless inputs (its loops would otherwise run to their
    # limits and hold a vmapped batch back); its profiles are NaN below
    H, theta_deg, params = safe_inputs(valid, H, theta_deg, params)
    theta = jnp.deg2rad(theta_deg)
    flowing = jnp.any(states.stable)
    i = jnp.argmax(jnp.where(states.stable, states.tH, -jnp.inf))

    def single():
        x_sel = jnp.log(jnp.where(flowing, states.tH[i], 1.0))
        x = implicit_root(jax.lax.stop_gradient(x_sel), H, theta, params, options, flowing)
        return (
            x,
            _profiles(x, H, theta, params, options, n_points, velocity),
            jnp.zeros_like(us[i]),
        )

    def multiple():
        u = implicit_nodes(jax.lax.stop_gradient(us[i]), H, theta, params, options, flowing)
        return u[0], _ms_profiles(u, H, theta, params, options, n_points, velocity), u

    x, flow, u = jax.lax.cond(thick & flowing, multiple, single) if thick_path else single()
    jam = _jammed_profiles(H, theta, params, n_points, velocity)
    prof = jax.tree_util.tree_map(lambda a, b: jnp.where(flowing, a, b), flow, jam)
    prof = jax.tree_util.tree_map(lambda a: jnp.where(valid, a, jnp.nan), prof)
    sol = _solution(
        prof,
        flowing=flowing,
        tH=jnp.where(flowing, jnp.exp(x), jnp.nan),
        max_eigenvalue=jnp.where(flowing, states.max_eigenvalue[i], jnp.nan),
        states=states,
        result=states.result,
    )
    return sol, _Nodes(u, (thick & flowing) if thick_path else jnp.asarray(False))


_solve_jit = eqx.filter_jit(_solve)


def _solve_at(
    H, theta_deg, params, switch, point, options, max_roots, n_points, velocity, thick_path
):
    """`_solve` at its known output `point` = (Solution, _Nodes): the same values, with
    derivatives by the implicit function theorem at each state and the profiles
    differentiated in forward mode from there, without the census (its scan, brackets,
    Newton and spectra): the tangent rule of `solve` (`programs.run_differentiable`).

    Every reported tH is a root of single shooting's F at (H, theta), where the profiles
    came from single shooting (a layer of H <= H_switch: also where the second look's
    profiles came from multiple shooting from fold_H_switch, the same state); otherwise
    the stable state's tH and profiles are those of its nodes, and another state (a thick
    layer's unstable continued state beside the one the second look found) has no nodes
    here: its derivative is NaN. `thick_path` (static) as in `solve`'s configurations:
    False (every H <= H_switch), True (traced: either path, a `lax.cond`) or "multiple"
    (a concrete H > H_switch: the nodes' path alone; where the second look's profiles of
    such a layer came from single shooting, their derivatives and tH's are NaN). The
    diagnostics carry no derivative, as in `_solve`."""
    sol, nodes = jax.lax.stop_gradient(point)
    valid = inputs_valid(H, theta_deg, params)
    H, theta_deg, params = safe_inputs(valid, H, theta_deg, params)
    theta = jnp.deg2rad(theta_deg)
    found = jnp.isfinite(sol.states.tH)
    at = found & (sol.states.tH == sol.tH)  # the stable state's row (none where jammed)
    inputs = (H, theta, params)

    def single():
        x = _roots_at(sol.states.tH, *inputs, options)
        x_sel = x[jnp.argmax(at)]
        flow = _profiles(x_sel, *inputs, options, n_points, velocity, forward=True)
        return jnp.exp(x), jnp.exp(x_sel), flow, jnp.zeros_like(nodes.u)

    def multiple():
        tH_all, u = _nodes_at(sol.states.tH, at, nodes.u, sol.flowing, *inputs, options)
        flow = _ms_profiles(u, *inputs, options, n_points, velocity, forward=True)
        return tH_all, jnp.exp(u[0]), flow, u

    if thick_path == "multiple":  # a concrete thick layer: its nodes alone are compiled
        tH_all, tH, flow, u = multiple()
        # (where the second look's profiles came from single shooting: no nodes)
        unknown = sol.flowing & ~nodes.multiple
        tH, flow = jax.tree_util.tree_map(
            lambda a: jnp.where(unknown, _nan_derivative(a, (H, theta, params)), a), (tH, flow)
        )
    elif thick_path:  # traced: H may be thin or thick
        tH_all, tH, flow, u = jax.lax.cond(nodes.multiple, multiple, single)
    else:
        tH_all, tH, flow, u = single()
    jam = _jammed_profiles(H, theta, params, n_points, velocity)
    prof = jax.tree_util.tree_map(lambda a, b: jnp.where(sol.flowing, a, b), flow, jam)
    prof = jax.tree_util.tree_map(lambda a: jnp.where(valid, a, jnp.nan), prof)
    states = eqx.tree_at(lambda s: s.tH, sol.states, jnp.where(found, tH_all, jnp.nan))
    out = _solution(
        prof,
        flowing=sol.flowing,
        tH=jnp.where(sol.flowing, tH, jnp.nan),
        max_eigenvalue=sol.max_eigenvalue,
        states=states,
        result=sol.result,
    )
    return out, _Nodes(u, nodes.multiple)


def _roots_at(tH, H, theta, params, options):
    """log tH of every reported state (NaN padded), each a root of single shooting's F at
    (H, theta), with its derivatives by the implicit function theorem there."""
    found = jnp.isfinite(tH)
    x = jnp.log(jnp.where(found, tH, 1.0))
    return jax.vmap(lambda x_, ok: implicit_root(x_, H, theta, params, options, ok))(x, found)


def _nodes_at(tH, at, u, ok, H, theta, params, options):
    """The multiple-shooting nodes u of the state in row `at` with their derivatives by the
    implicit function theorem (where `ok`), and every row's tH: that row's from its nodes,
    any other's with a NaN derivative (it has no nodes here)."""
    u = implicit_nodes(u, H, theta, params, options, ok)
    others = _nan_derivative(tH, (H, theta, params))
    return jnp.where(at, jnp.exp(u[0]), others), u


def _census_at(H, theta_deg, params, switch, point, options, max_roots, thick_path):
    """`_census` at its known output `point` = (states, nodes, thick), the second look's
    rows included: the same values, every reported tH with its derivative (`_roots_at`
    where single shooting found the states; otherwise the continued state's from its nodes,
    and a state the second look added beside it with a NaN derivative): the tangent rule
    of `flowing_states`. `thick_path` as in `_solve_at`."""
    states, u, thick = jax.lax.stop_gradient(point)
    valid = inputs_valid(H, theta_deg, params)
    H, theta_deg, params = safe_inputs(valid, H, theta_deg, params)
    inputs = (H, jnp.deg2rad(theta_deg), params)
    found = jnp.isfinite(states.tH)
    # the continued state's row: the only one, or the unstable one beside the second look's
    at = found & (~states.stable | (jnp.sum(found) == 1))

    def single():
        return jnp.exp(_roots_at(states.tH, *inputs, options)), jnp.zeros_like(u)

    def multiple():
        return _nodes_at(states.tH, at, u, jnp.any(at), *inputs, options)

    if thick_path == "multiple":
        tH, u = multiple()
    elif thick_path:
        tH, u = jax.lax.cond(thick, multiple, single)
    else:
        tH, u = single()
    return eqx.tree_at(lambda s: s.tH, states, jnp.where(found, tH, jnp.nan)), u, thick


def _run_census(args, static):
    """`flowing_states`' answer on concrete inputs ((states, nodes, thick), and no separate
    point: `_census_at` takes the output itself): the census's stored program, then the
    second look at a jammed verdict."""
    H, theta_deg, params, _ = args
    options, max_roots, thick_path = static
    census = (options, max_roots, bool(thick_path))
    states, u, thick = programs.run("flowing_states", _census, _census_jit, args, census)
    return (_second_look(states, H, theta_deg, params, options)[0], u, thick), None


def _census_like(args, static):
    """The shapes of `_run_census`'s output (the census program's: its compilation
    starts), or None."""
    options, max_roots, thick_path = static
    census = (options, max_roots, bool(thick_path))
    return programs.prefetch("flowing_states", _census, args, census)


def _statics_of(H, options, *rest):
    """The one configuration of `solve` or `flowing_states` (`rest`, then the path): a
    concrete thick layer's path is "multiple" (its derivatives' nodes alone)."""
    thick = may_be_thick(H, options)
    return ((options, *rest, "multiple" if thick and is_concrete(H) else thick),)


@jax.custom_jvp
def _nan_derivative(x, inputs):
    """x, whose derivative w.r.t. `inputs` is unknown here: NaN in every direction."""
    return x


@_nan_derivative.defjvp
def _nan_derivative_jvp(primals, tangents):
    x, _ = primals
    return x, jnp.full_like(x, jnp.nan)


def _solve_program(args, static):
    """`_solve` on concrete inputs: two programs (stored ones, see `_programs`, where the
    store is on): the census of `flowing_states` and the profiles of the stable state (by
    single shooting as `profiles` does, or by multiple shooting from its nodes). Each is
    shared with the other entry points; one fused program cost 18-33 s more of compilation
    in a process that also called `flowing_states` (it inlines the census again)."""
    H, theta_deg, params, _ = args
    options, max_roots, n_points, velocity, thick_path = static
    census = (options, max_roots, bool(thick_path))  # (the program of `flowing_states`)
    states, u, thick = programs.run("flowing_states", _census, _census_jit, args, census)
    # the choice in numpy: eager jnp operations would each compile a small program
    stable, tH = np.asarray(states.stable), np.asarray(states.tH)
    flowing = bool(stable.any())
    valid = int(states.result._value) != int(RESULTS.invalid_input._value)
    i = int(np.argmax(np.where(stable, tH, -np.inf)))
    multiple = flowing and valid and bool(thick)
    if not (flowing and valid):
        prof = _jammed_profiles_jit(H, theta_deg, params, n_points, velocity, valid)
    elif multiple:
        args, static = (u, H, theta_deg, params), (options, n_points, velocity)
        prof = programs.run("ms_profiles", _ms_profiles_of, _ms_profiles_jit, args, static)
    else:
        args, static = (jnp.asarray(tH[i]), H, theta_deg, params), (options, n_points, velocity)
        prof = programs.run("profiles", _profiles_of, _profiles_jit, args, static)
    lam = float(np.asarray(states.max_eigenvalue)[i]) if flowing else np.nan
    sol = _solution(
        prof,
        flowing=jnp.asarray(flowing),
        tH=jnp.asarray(tH[i] if flowing else np.nan),
        max_eigenvalue=jnp.asarray(lam),
        states=states,
        result=states.result,
    )
    return sol, _Nodes(u if multiple else jnp.zeros_like(u), jnp.asarray(multiple))


def _run_solve(args, static):
    """`solve`'s answer on concrete inputs ((Solution, _Nodes), and no separate point: the
    tangent rule `_solve_at` takes the output itself): `_solve_program`, then the second
    look at a jammed verdict."""
    H, theta_deg, params, _ = args
    options, max_roots, n_points, velocity, _ = static
    sol, nodes = _solve_program(args, static)
    states, look = _second_look(sol.states, H, theta_deg, params, options)
    if look is not None and look.found[0]:  # the stable state missed by the scan
        tH = float(look.tH[0])
        sol, nodes = _solution_of(states, tH, args, options, n_points, velocity, max_roots)
    elif look is not None:
        sol = eqx.tree_at(lambda s: (s.states, s.result), sol, (states, states.result))
    return (sol, nodes), None


def _solve_like(args, static):
    """The shapes of `solve`'s output (Solution, _Nodes), from the shapes of the programs
    it runs (`programs.prefetch`: their compilation starts), or None."""
    H, theta_deg, params, _ = args
    options, max_roots, n_points, velocity, thick_path = static
    census_static = (options, max_roots, bool(thick_path))
    census = programs.prefetch("flowing_states", _census, args, census_static)
    if census is None:
        return None
    states, u, _ = census
    # the profiles' program of the path the value takes (a thin layer's also for a jammed
    # verdict's second look)
    prof_static = (options, n_points, velocity)
    if thick_path == "multiple":
        u0 = np.zeros(u.shape, u.dtype)
        prof = programs.prefetch("ms_profiles", _ms_profiles_of, (u0, *args[:3]), prof_static)
    else:
        prof_args = (np.float64(1.0), H, theta_deg, params)
        prof = programs.prefetch("profiles", _profiles_of, prof_args, prof_static)
    if prof is None:
        return None
    scalar = jax.ShapeDtypeStruct((), np.float64)
    flag = jax.ShapeDtypeStruct((), np.bool_)
    sol = _solution(
        prof, flowing=flag, tH=scalar, max_eigenvalue=scalar, states=states, result=states.result
    )
    return sol, _Nodes(u, flag)


def solve(
    H: Scalar,
    theta_deg: Scalar,
    params: Params = Params(),
    *,
    n_points: int = 201,
    velocity: bool = True,
    max_roots: int = 8,
    options: Options = Options(),
    throw: bool = True,
) -> Solution:
    """The linearly stable flowing state at (H, theta_deg) and its profiles.

    **Arguments:**

    - `H`: layer thickness in grain diameters (scalar, > 0, traced).
    - `theta_deg`: inclination in degrees (scalar, in (0, 90), traced).
    - `params`: a `jaxchute.Params`.
    - `n_points`: number of profile points, uniformly spaced from z = 0 to z = H (static).
    - `velocity`: integrate the velocity profile (static); with False no velocity is
      integrated and `Solution.v` is None.
    - `max_roots`, `options`, `throw`: as in `flowing_states`.

    **Returns:** a `Solution` with `flowing`, `tH`, `z`, `t`, `phi`, `p`, `sigma`, `v`
    (velocity in units of `k sqrt(g d)`), `max_eigenvalue`, all `states`, and `result`.

    Derivatives (`jax.grad`, `jax.jvp`, `jax.jacrev`, ...) of `tH`, of every state's tH
    and of the profiles with respect to H, theta_deg and every `Params` leaf come from the
    implicit function theorem at each state (Newton is not differentiated), the profiles
    differentiated in forward mode from there. Under an eager `jax.grad` the value is the
    plain call's (its stored programs, the second look included) and the derivatives a
    small program of their own; under the user's `jit` the same rule is traced.
    """
    H, theta_deg, params = prepare(H, theta_deg, params, "solve")
    args = (H, theta_deg, params, as_float64(options.H_switch))

    def statics_of(args_):
        return _statics_of(args_[0], options, max_roots, n_points, velocity)

    if all(is_concrete(x) for x in jax.tree_util.tree_leaves(args)):
        sol = _run_solve(args, statics_of(args)[0])[0][0]
    else:
        rule = (_solve_at, programs.Output(_solve_like))
        paths = (False, True, "multiple")
        rules = {(options, max_roots, n_points, velocity, t): rule for t in paths}
        sol = programs.run_differentiable(
            "solve", _solve, _solve_jit, args, statics_of, lambda _: True, rules, _run_solve
        )[0]
    return eqx.tree_at(lambda s: s.result, sol, _throw_if_failed(sol.result, throw, "solve"))


def _solution_of(states, tH, args, options, n_points, velocity, max_roots):
    """The (Solution, _Nodes) of a stable state found by the second look: above
    Options.fold_H_switch, `solve` by multiple shooting from fold_H_switch (the path that
    found it there) if it lands on this state; else profiles by single shooting from its
    tH (the path that found it otherwise: the branch followed from its fold)."""
    H, theta_deg, params, _ = args
    i = int(np.argmax(np.asarray(states.stable)))
    prof = None
    if float(H) > options.fold_H_switch and options.H_switch != float("inf"):
        static = (options, max_roots, n_points, velocity, True)
        sol, nodes = _solve_program(
            (H, theta_deg, params, as_float64(options.fold_H_switch)), static
        )
        if bool(sol.flowing) and abs(float(sol.tH) / tH - 1) < 1e-8:
            prof = sol
    if prof is None:
        prof = profiles(
            tH, H, theta_deg, params, n_points=n_points, velocity=velocity, options=options
        )
        nodes = _Nodes(jnp.zeros(ms.n_unknowns(options)), jnp.asarray(False))
    sol = _solution(
        prof,
        flowing=jnp.asarray(True),
        tH=jnp.asarray(tH),
        max_eigenvalue=states.max_eigenvalue[i],
        states=states,
        result=RESULTS.successful,
    )
    return sol, nodes
