"""A second look at "jammed": the stable state sought along its branch, or the verdict
certified by the threshold.

Why: a root scan of F can walk past the pair of roots that holds the stable state (just
above theta_stop the pair is as narrow as sqrt(theta - theta_stop); in the layers that fits
of experimental data reach it is 2e-4 wide in tH at H = 80 and narrows as theta grows), and
a point that flows is then reported jammed. A scan that finds a stable state needs no
second look: the state is a converged root whose linearised spectrum was computed. A scan
that finds none is checked against the threshold, theta_stop(H), the smallest angle at
which a layer of thickness H has a stable state:

- theta <= theta_inf, or theta <= theta_stop(H): jammed by definition (certified);
- theta > theta_stop(H): the stable state is sought along its branch. Above
  `Options.fold_H_switch` it is first continued by multiple shooting from a thinner,
  steeper layer (the thick-layer path of `flowing_states`, started at fold_H_switch
  rather than at `Options.H_switch`): at the fitted parameters (a, b, beta, z0) =
  (3.075, 0.3443, 2.565, 0.116), 22 of 64 random points (H 20-80, theta 21.3-22.5 deg)
  that single shooting's scan called jammed flow, all but one thicker than 55, and there
  the branch followed by single shooting can jump to a neighbouring pair's root (the
  pairs crowd within 1e-3 in log tH). Up to fold_H_switch, or where that continuation
  finds nothing, the branch is followed by single shooting from the fold where it is born
  (`_stable_branch.follow`). A state found and stable: flowing. A branch followed to theta
  whose state is unstable: jammed (the stable window has closed: at z0 = 1e-5, H = 60,
  the stable branch born at 19.88 deg is unstable from 25 deg on). No state found:
  `not_converged`, never "jammed". So is a point whose threshold search itself fails.
- Layers thicker than H_switch are solved by that path already, started at H_switch; a
  start at fold_H_switch is tried too (at the fit of Forterre & Pouliquen's law, H = 90
  and 120, 0.25 deg above theta_stop, the start at 80 found no stable state, and no
  single shooting reaches there to follow the branch): none found, `not_converged`.

theta_stop(H) falls as H grows (the fold curve is followed under that constraint), so one
threshold certifies every jammed point of a thinner layer at a lower angle: thresholds are
computed from the thickest candidate down, and only where no thicker one decides.

This runs in Python, on concrete results, after the compiled solve: the threshold and the
branch are separate compiled programs, run only for the points that need them. Under a
user's `jax.jit`, `jax.vmap` or `jax.grad` (traced inputs) it does not run.
"""

import dataclasses
import sys

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from . import _programs as programs
from ._config import as_float64
from ._options import Options
from ._results import RESULTS
from ._stable_branch import follow

_MAX_ROOTS = 8  # flowing_states' default: its program is shared


@dataclasses.dataclass
class SecondLook:
    """Per point (numpy arrays): `found` a stable state missed by the scan (its `tH` and
    `max_eigenvalue`), `failed` no stable state found although theta > theta_stop(H)
    (report `not_converged`)."""

    found: np.ndarray
    tH: np.ndarray
    max_eigenvalue: np.ndarray
    failed: np.ndarray


def _branch_state(x_f, theta_f_deg, H, theta_deg, params, options):
    theta_f, theta = jnp.deg2rad(theta_f_deg), jnp.deg2rad(theta_deg)
    return follow(x_f, theta_f, H, theta, params, options)


_branch_state_jit = eqx.filter_jit(_branch_state)


def _along_branch(threshold, H, theta_deg, params, options):
    """(tH, max_eigenvalue, followed) of the stable branch at theta_deg, from the fold."""
    x_f, theta_f_deg = jnp.log(threshold.tH), threshold.theta_stop_deg
    args = (x_f, theta_f_deg, as_float64(H), as_float64(theta_deg), params)
    point = programs.run("stable_branch", _branch_state, _branch_state_jit, args, (options,))
    return float(jnp.exp(point.x)), float(point.max_eigenvalue), bool(point.ok)


def _continued(H, theta_deg, params, options):
    """(tH, max_eigenvalue, found) of the stable state continued by multiple shooting from
    (fold_H_switch, theta + ms_theta_lift): the program that solves layers thicker than
    H_switch, with fold_H_switch in its place."""
    from ._states import _census, _census_jit  # noqa: PLC0415 - _states calls this

    args = (as_float64(H), as_float64(theta_deg), params, as_float64(options.fold_H_switch))
    static = (options, _MAX_ROOTS, True)
    states = programs.run("flowing_states", _census, _census_jit, args, static)[0]
    stable = np.asarray(states.stable)
    if not stable.any():
        return np.nan, np.nan, False
    i = int(np.argmax(stable))
    return float(states.tH[i]), float(states.max_eigenvalue[i]), True


def _say(progress, what, H, theta_deg):
    if progress:
        sys.stderr.write(f"[jaxchute] second look, {what}: H = {H:g}, theta = {theta_deg:g}\n")


def second_look(H, theta_deg, params, options: Options, candidate, progress=False):
    """The second look at the points `candidate` (jammed by the scan, valid input): see
    the module docstring. `H`, `theta_deg`, `candidate`: flat numpy arrays."""
    from ._threshold import theta_inf, theta_stop  # noqa: PLC0415 - imports _states

    H, theta_deg = np.asarray(H, dtype=float), np.asarray(theta_deg, dtype=float)
    n = H.shape[0]
    look = SecondLook(
        found=np.zeros(n, bool),
        tH=np.full(n, np.nan),
        max_eigenvalue=np.full(n, np.nan),
        failed=np.zeros(n, bool),
    )
    open_ = np.asarray(candidate, bool) & (theta_deg > float(theta_inf(params)))
    thresholds = {}  # by H: a row of a grid at one thickness computes its threshold once
    for i in np.argsort(-H, kind="stable"):
        if not open_[i]:
            continue
        if H[i] not in thresholds:
            _say(progress, "threshold", H[i], theta_deg[i])
            thresholds[H[i]] = theta_stop(
                H[i], params, options=options, full_output=True, throw=False
            )
        thr = thresholds[H[i]]
        if not bool(jnp.isfinite(thr.theta_stop_deg)):
            # no threshold: a failed search cannot certify "jammed" (`not_converged`); a
            # threshold known not to exist in range (no stable state below H_max, say)
            # leaves the verdict as it is
            open_[i] = False
            look.failed[i] = bool(
                (thr.result == RESULTS.not_converged) | (thr.result == RESULTS.integration_failed)
            )
            continue
        ts = float(thr.theta_stop_deg)
        open_ &= ~((H <= H[i]) & (theta_deg <= ts))  # jammed, certified
        if not open_[i]:
            continue
        open_[i] = False
        found = False
        if options.fold_H_switch < H[i] and options.H_switch != float("inf"):
            _say(progress, "continued by multiple shooting", H[i], theta_deg[i])
            tH, lam, found = _continued(H[i], theta_deg[i], params, options)
            found = found and lam < 0
        if not found and H[i] <= options.H_switch:
            _say(progress, "followed from its fold", H[i], theta_deg[i])
            tH, lam, followed = _along_branch(thr, H[i], theta_deg[i], params, options)
            found = followed and lam < 0
            look.failed[i] = not followed  # followed to an unstable state: the window closed
        elif not found:  # thicker than single shooting goes: multiple shooting found none
            look.failed[i] = True
        if found:
            look.found[i], look.tH[i], look.max_eigenvalue[i] = True, tH, lam
    return look
