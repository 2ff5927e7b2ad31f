r"""Calibration: fit model parameters to digitised H_stop(theta) data with optax.

The misfit is a sum over data points of squared residuals of the fold of the stable branch:
by default in angle, $r_i = (\theta_{stop}(H_i) - \theta_i)/\sigma_{\theta,i}$, which stays
finite where $H_{stop}$ diverges; optionally in thickness, $r_i = (\log H_{stop}(\theta_i) -
\log H_i)/(\sigma_{H,i}/H_i)$.

Each point's fold is tracked by continuation in the parameters: one optimiser step runs a
few Newton iterations of the 2x2 fold system from the previous step's solution (no
bracketing scan), differentiates through the implicit function theorem, and applies the optax
update, all in one jitted call. The full solve of every point's fold (`fold_curve`: the
bracketing search, which finds the *stable* branch's fold, at the steep end of the data,
then continuation from point to point with the bracketing search as the fallback) starts
the fit and repairs a point whose tracking fails; the bracketing search at every point
checks the final answer.
"""

import dataclasses
import os
import sys
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from . import _programs as programs
from ._data import HstopData, load_hstop_csv
from ._folds import fold_curve, fold_system, implicit_fold
from ._inputs import prepare_params
from ._newton import Step, newton
from ._options import Options
from ._params import Params
from ._results import RESULTS
from ._threshold import (
    THETA_C_H,
    anchor_thicknesses,
    h_stop,
    prefetch_theta_stop_from_anchor,
    theta_c,
    theta_inf,
    theta_stop,
    theta_stop_from_anchor,
    thick_layer_limit,
)

# name -> (to unconstrained, from unconstrained): every optimiser step stays in range
_TRANSFORMS = {
    "a": (jnp.log, jnp.exp),
    "b": (jnp.log, jnp.exp),
    "z0": (jnp.log, jnp.exp),
    "beta": (lambda v: jnp.log(v - 1.0), lambda s: 1.0 + jnp.exp(s)),
    "alpha0": (lambda v: jnp.log(v / (1.0 - v)), jax.nn.sigmoid),
}
FITTABLE = tuple(_TRANSFORMS)
DEFAULT_FREE = ("b", "z0")  # what H_stop data determine: see `fit`
_TRACK_ITERS = 14


@dataclasses.dataclass(frozen=True)
class FitResult:
    """The outcome of `jaxchute.fit`.

    - `params`: the fitted `Params` (frozen fields exactly as given).
    - `free`: names of the fitted parameters, the order of `correlation` and `gn_*`.
    - `loss_history`: the mean squared weighted residual at every step.
    - `stderr`: name -> one-standard-deviation error from the Gauss-Newton matrix
      (J^T J)^-1, J = d residuals / d params; scaled by the residual variance
      chi2/(n - n_free) when the data carry no uncertainties (as `scipy.optimize.curve_fit`).
    - `correlation`: correlation matrix of the free parameters.
    - `gn_eigenvalues`, `gn_eigenvectors`: of J_rel^T J_rel with J_rel = d r/d log(param),
      ascending; a small eigenvalue's eigenvector (a column) is a combination of relative
      parameter changes the data hardly constrain.
    - `residuals`: model - data, in degrees (`residual="theta"`) or in log H (`"H"`).
    - `model`: theta_stop(H_i) in degrees, or H_stop(theta_i).
    - `unreachable`: data points at or below the fitted model's thick-layer limit theta_c
      (theta_inf where theta_c could not be computed: `theta_c_deg` NaN), which no layer
      of the model matches (reported, not dropped; with `residual="H"` those
      with an infinite model H_stop carry no weight).
    - `converged`, `message`, `n_steps`, `n_restarts` (optimiser state restarts after a
      stall), `n_repairs` (bracketing re-solves after a failed continuation), `wall_time`
      (s, including compilation), `compile_time` (s, the first step and the initial solve),
      `misfit_rms` (of `residuals`),
      `chi2` (of the data; `prior_chi2` the priors' part), `theta_c_deg`,
      `theta_c_error_deg`, `theta_inf_deg` of the fitted model.
    - `prior`: the priors given, `absolute_sigma`: whether the data carried uncertainties
      (else the errors are scaled by chi2/dof).
    - `intervals`: name -> (low, high), the 68 % profile-likelihood interval (chi2
      minimised over the other free parameters rises by 1, times chi2/dof without
      uncertainties). Where chi2 does not rise that much within a factor e^5 of the value
      (in the optimiser's variable), the side is open and reported at the edge of the
      parameter's domain (0 or inf for a, b, z0; 1 or inf for beta; 0 or 1 for alpha0):
      the data do not bound it there. NaN where a refit failed. Empty unless asked.
    - `profiles`: name -> (values, rise), the points of each profile computed for its
      interval, ascending in the parameter: the rise of the profiled chi2 over its minimum,
      in the units of the interval (1 at its ends; chi2/dof without uncertainties).
      `plot.profile_figure` draws them beside the Gauss-Newton parabola. Empty unless
      `intervals`.
    - `multistart`: with `fit(..., starts=...)`, where each start's descent ended (see
      `_multistart.MultiStart`: starts, ends, loss, converged, best, distance, same).

    `print(result)` gives a report in the layout of lmfit's `fit_report`.
    """

    params: Params
    free: tuple
    residual: str
    loss_history: np.ndarray
    stderr: dict
    correlation: np.ndarray
    gn_eigenvalues: np.ndarray
    gn_eigenvectors: np.ndarray
    residuals: np.ndarray
    model: np.ndarray
    unreachable: np.ndarray
    converged: bool
    message: str
    n_steps: int
    n_restarts: int
    n_repairs: int
    wall_time: float
    compile_time: float
    misfit_rms: float
    chi2: float
    theta_c_deg: float
    theta_c_error_deg: float
    theta_inf_deg: float
    data: HstopData
    prior: dict = dataclasses.field(default_factory=dict)
    prior_chi2: float = 0.0
    absolute_sigma: bool = False
    intervals: dict = dataclasses.field(default_factory=dict)
    profiles: dict = dataclasses.field(default_factory=dict)
    multistart: object = None  # a `MultiStart` when `fit(..., starts=...)`

    def __str__(self) -> str:
        from ._fit_report import fit_report  # noqa: PLC0415

        return fit_report(self)

    def to_dict(self) -> dict:
        """A JSON-serialisable summary (strict JSON: inf and nan as the strings "inf" and
        "nan")."""
        p = self.params
        return _strict(
            {
                "data": self.data.name,
                "n_points": len(self.data),
                "free": list(self.free),
                "residual": self.residual,
                "params": {n: float(getattr(p, n)) for n in ("a", "b", "beta", "alpha0", "z0")},
                "stderr": {k: float(v) for k, v in self.stderr.items()},
                "correlation": np.asarray(self.correlation).tolist(),
                "gn_eigenvalues": np.asarray(self.gn_eigenvalues).tolist(),
                "gn_eigenvectors": np.asarray(self.gn_eigenvectors).tolist(),
                "misfit_rms": self.misfit_rms,
                "chi2": self.chi2,
                "residuals": np.asarray(self.residuals).tolist(),
                "model": np.asarray(self.model).tolist(),
                "unreachable": np.flatnonzero(self.unreachable).tolist(),
                "theta_c_deg": self.theta_c_deg,
                "theta_c_error_deg": self.theta_c_error_deg,
                "theta_inf_deg": self.theta_inf_deg,
                "converged": self.converged,
                "message": self.message,
                "n_steps": self.n_steps,
                "n_restarts": self.n_restarts,
                "n_repairs": self.n_repairs,
                "wall_time_s": self.wall_time,
                "compile_time_s": self.compile_time,
                "loss_history": np.asarray(self.loss_history).tolist(),
                "prior": {k: list(v) for k, v in self.prior.items()},
                "prior_chi2": self.prior_chi2,
                "absolute_sigma": self.absolute_sigma,
                "intervals": {k: list(v) for k, v in self.intervals.items()},
                "profiles": {
                    k: {"values": np.asarray(v).tolist(), "rise": np.asarray(r).tolist()}
                    for k, (v, r) in self.profiles.items()
                },
                "aic": _information(self)[0],
                "bic": _information(self)[1],
                "multistart": None if self.multistart is None else self.multistart.to_dict(),
            }
        )


def _strict(obj):
    """Every float that is inf or nan as a string: JSON has neither."""
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    return obj


def _information(res: "FitResult"):
    """(AIC, BIC) as lmfit defines them for least squares: n log(chi2/n) + 2k, + k log n."""
    n, k = int(np.sum(np.isfinite(res.residuals))), len(res.free)
    if n == 0 or res.chi2 <= 0:
        return float("nan"), float("nan")
    base = n * np.log(res.chi2 / n)
    return float(base + 2 * k), float(base + k * np.log(n))


def _set(base, names, values):
    return eqx.tree_at(lambda p: [getattr(p, n) for n in names], base, list(values))


def z_of(params, free):
    """The optimiser's variables of `params`: the free ones transformed, the others 0
    (unused: `_unpack` takes them from the base)."""
    return jnp.stack(
        [_TRANSFORMS[n][0](getattr(params, n)) if n in free else 0.0 for n in FITTABLE]
    )


def _unpack(z, base, free_mask):
    """Params with the free ones (`free_mask` 1) from z and the others exactly as in base.

    Why every fittable parameter is in z, free or not: one compiled step serves every
    choice of `free` (and a profile, which freezes one more), instead of one per choice."""
    values = [
        jnp.where(free_mask[i] > 0, _TRANSFORMS[n][1](z[i]), getattr(base, n))
        for i, n in enumerate(FITTABLE)
    ]
    return _set(base, FITTABLE, values)


def _model_of(u, mode):
    return jnp.rad2deg(u[1]) if mode == "theta" else u[1]


def _track_newton(u0, fixed, params, options, mode):
    """Newton on the fold system from a nearby solution u0 (the previous step's). Fails fast
    instead of wandering: a step beyond the trust scale, a step that does not contract (Newton
    near a regular root converges quadratically), or more than `_TRACK_ITERS` iterations.
    Returns (u, ok, J), J the Jacobian at the last iterate."""
    scale = jnp.array([1.0, 1.0 if mode == "H" else 0.035])

    def linearise(u):
        jet = fold_system(u, fixed, params, options, mode)
        return jet.G, jet.J, jnp.asarray(True), jet.J

    def fail_fast(u, d, G, state):
        size = jnp.max(jnp.abs(d) / scale)
        stalls = (state.k > 1) & (size > 0.9 * state.size) & (size > 1e-9)
        bad = ~jnp.isfinite(size) | (size > 1.0) | stalls
        return Step(scale=jnp.asarray(1.0), size=size, converged=size < 1e-11, reject=bad)

    s = newton(linearise, fail_fast, u0, _TRACK_ITERS, jnp.eye(2))
    return s.u, s.converged, s.last


def _tracked(params, us, fixed, options, mode):
    """Continue every point's fold from `us` to `params`: (u, ok) per point, u carrying
    implicit-function-theorem derivatives w.r.t. params.

    The points one after the other (`lax.map`), not in `vmap`'s lock-step lanes: each
    point's Newton stops when it has converged, where the lanes ran every point to the
    slowest one's iterations, and no while loop is batched (JAX batches a loop body again
    until the batched carries settle). A fit of 18 points (forterre 2003): empty cache 43.8
    -> 35.0 s, a second fit 2.8 -> 1.9 s, warm 8.3 -> 6.6 s; the step's program traced in
    2.5-2.9 s instead of 3.4-4.7 and compiled in 28 % less CPU (2026-12-25)."""

    def one(u0, f):
        # the iterations carry no derivatives (under the step's `jacfwd` they would carry
        # tangents through every loop); only `implicit_fold` at the answer is differentiated
        u0, f_, params_ = jax.lax.stop_gradient((u0, f, params))
        u, conv, J = _track_newton(u0, f_, params_, options, mode)
        birth = (J[1, 0] < 0) & (J[0, 1] > 0)  # still the birth of a pair as y grows
        ok = conv & birth
        return implicit_fold(jnp.where(ok, u, u0), f, params, options, mode, ok), ok

    return jax.lax.map(lambda a: one(*a), (us, fixed))


def _weighted(u, ok, target, scale, weight, mode):
    model = jax.vmap(lambda v: _model_of(v, mode))(u)
    r = jnp.where(ok & (weight > 0), (model - target) / scale, 0.0)
    return r, jnp.all(ok | (weight == 0))


def _dphys_dz(z):
    """d param / d unconstrained variable, per fittable parameter."""
    return jnp.stack([jax.grad(_TRANSFORMS[n][1])(z[i]) for i, n in enumerate(FITTABLE)])


def _prior_residuals(z, prior):
    """(p - mean) / sigma per fittable parameter; `prior` rows: mean, 1/sigma (0: none)."""
    p = jnp.stack([_TRANSFORMS[n][1](z[i]) for i, n in enumerate(FITTABLE)])
    return (p - prior[0]) * prior[1]


def _step_of(
    z,
    opt_state,
    us,
    fixed,
    target,
    scale,
    weight,
    base,
    prior,
    free_mask,
    frozen,
    optimizer,
    options,
    mode,
):
    """One optimiser step: residuals r (the data's, then the priors') and their Jacobian
    dr/dz by forward mode through the implicit function theorem (a few tangents, no reverse
    pass), the gradient of the loss sum(r**2)/n_data as 2 J^T r/n_data, and the optax
    update. z holds every fittable parameter; those not in `free_mask` keep their base
    values. The columns of `frozen` parameters (the ones not free, and a profile's fixed
    one) are zero, so they do not move. Returns the new z and state, the folds at z, the
    loss, gradient norm, whether every fold was tracked, r and J at z, and the folds'
    linear prediction at the new z (u where a fold has none): where the next step's
    tracking starts, so that its trial points are one step from their start, not two
    (12-44 % fewer steps on the shipped sets, `benchmarks/fit_optimisers.py`). With
    Levenberg-Marquardt that tracking is the one the accepted trial made (the same start,
    the same z), done once more instead of a third time here: the folds at the new z are
    not tracked in this step (a third copy of the tracking, one diffrax solve of four in
    the compiled step, `benchmarks/program_compile.py fit_step`). Where the tracking from
    the prediction fails (only possible where the optimiser did not evaluate the loss at
    its step, as a first-order one such as adam does not), the next step loses that fold
    and the descent re-solves it (a repair).

    Every fold at a trial point (the optimiser's `value_fn`), and at the new z in the next
    step, is tracked from its linear prediction u + (du/dz)(z_new - z), du/dz coming with J
    from the same forward pass. Tracked from u itself, a step that moved a fold by more than
    `_track_newton`'s trust scale failed, and the damping grew until the step was small
    enough: the shipped datasets took 19, 13 and 44 steps, though the linear model had
    predicted each accepted step's reduction of chi2 to within 3 %; from the prediction,
    6, 6 and 10 steps to the same minima (`benchmarks/fit_optimisers.py`)."""
    n = jnp.sum(weight > 0)

    def residuals_at(z, start):
        u, ok = _tracked(_unpack(z, base, free_mask), start, fixed, options, mode)
        r, all_ok = _weighted(u, ok, target, scale, weight, mode)
        return jnp.concatenate([r, _prior_residuals(z, prior)]), u, (ok, all_ok)

    def linearised(z):  # r and u at z, with their derivatives by forward mode
        r, u, aux = residuals_at(z, us)
        return (r, u), (r, jax.lax.stop_gradient(u), aux)

    (J, dU), (r, u, (ok, all_ok)) = jax.jacfwd(linearised, has_aux=True)(z)
    J = J * (1.0 - frozen)[None, :]
    # no prediction for a fold that was not tracked, or whose derivative is not finite (its
    # trial folds start from u itself, as before)
    predictable = ok & jnp.all(jnp.isfinite(dU), axis=(1, 2))
    dU = jnp.where(predictable[:, None, None], dU * (1.0 - frozen)[None, None, :], 0.0)

    def folds_at(z_new):
        """The folds at z_new, tracked from their linear prediction u + dU (z_new - z),
        which lies close to them wherever the linear model predicts the step well (a
        start at u itself fails `_track_newton`'s trust scale once a fold moves by more)."""
        predicted = u + dU @ (z_new - z)
        return _tracked(_unpack(z_new, base, free_mask), predicted, fixed, options, mode)

    def value_fn(z_new, residuals=None, jacobian=None):  # optax line searches pass extra args on
        u_new, ok_new = folds_at(z_new)
        r_new, all_ok_new = _weighted(u_new, ok_new, target, scale, weight, mode)
        r_new = jnp.concatenate([r_new, _prior_residuals(z_new, prior)])
        return jnp.where(all_ok_new, jnp.sum(r_new**2) / n, jnp.inf)

    loss = jnp.where(all_ok, jnp.sum(r**2) / n, jnp.inf)
    grad = 2.0 * (J.T @ r) / n
    updates, opt_state = optimizer.update(
        grad, opt_state, z, value=loss, grad=grad, value_fn=value_fn, residuals=r, jacobian=J
    )
    z_new = optax.apply_updates(z, updates)
    # the next step's folds start from their prediction at z_new; tracked here, they would
    # be a third copy of the tracking in this program (see the docstring)
    u_next = u + dU @ (z_new - z)
    return z_new, opt_state, u, loss, optax.tree.norm(grad), all_ok, r, J, u_next


_step_jit = eqx.filter_jit(_step_of)


def _step(arrays, static):
    """`_step_of`, through a stored program where the optimiser has a stable name (as
    `levenberg_marquardt`'s; an optax transformation is traced in every process)."""
    return programs.run("fit_step", _step_of, _step_jit, arrays, static)


def _full_of(fixed, params, bracket_every_point, options, mode):
    u, ok, _, _ = fold_curve(fixed, params, options, mode, bracket_every_point)
    return u, ok


_full_jit = eqx.filter_jit(_full_of)


def _full(fixed, params, options, mode, bracket_every_point=False):
    """The stable branch's fold at every point, by continuation from the steep end with
    the bracketing search as the fallback (`fold_curve`), or by the bracketing search at
    every point: one program for both."""
    args = (fixed, params, jnp.asarray(bracket_every_point))
    return programs.run("fit_folds", _full_of, _full_jit, args, (options, mode))


class _Named(optax.GradientTransformationExtraArgs):
    """An optax transformation whose repr names its configuration, not the addresses of
    its functions: the key of its stored fit-step program (see `_programs`)."""

    def __repr__(self):
        return self.name


class _DampingTrial(eqx.Module):
    """One try of a Levenberg-Marquardt step: the damping tried, how many tries so far,
    whether the step it gave went downhill, the step and the loss it led to."""

    damping: jax.Array
    n_trials: jax.Array
    accepted: jax.Array
    direction: jax.Array
    value: jax.Array


class _LMState(NamedTuple):
    damping: jax.Array
    trials: jax.Array  # value evaluations of the last update (diagnostic)
    accepted: jax.Array  # whether the last update found a downhill step
    predicted: jax.Array  # its reduction of sum(r**2) by the linear model, relative
    actual: jax.Array  # its actual reduction, relative
    step: jax.Array  # max |d| (unconstrained variables: relative change of a, b, z0)
    # the relative reduction of sum(r**2) that the undamped Gauss-Newton step would give at
    # the point the last update started from: |P r|^2/|r|^2, P the projection on J's columns
    reducible: jax.Array


def _reducible(jacobian, residuals):
    """|P r|^2 / |r|^2, P the orthogonal projection on the columns of J: the relative
    reduction of sum(r**2) the full Gauss-Newton step predicts, the squared cosine between r
    and J's column space. Scale-free, and large in a flat valley where the gradient is
    small but the curvature smaller still (a least-squares SVD: no inverse of a nearly
    singular J^T J)."""
    coef = jnp.linalg.lstsq(jacobian, residuals)[0]
    explained = jacobian @ coef
    return (explained @ explained) / jnp.maximum(residuals @ residuals, 1e-300)


def levenberg_marquardt(
    damping0: float = 1e-3,
    increase: float = 10.0,
    decrease: float = 0.3,
    max_trials: int = 16,
    scaled: bool = True,
) -> optax.GradientTransformationExtraArgs:
    """Levenberg-Marquardt as an optax transformation of a least-squares loss.

    `update` needs the extra arguments `residuals` r, `jacobian` J (d r/d params), `value`
    (the loss at params) and `value_fn`. The step d solves (J^T J + lambda diag(J^T J)) d =
    -J^T r (Marquardt's scaling: invariant to the parameters' units; `scaled=False`:
    Levenberg's lambda I, as `optimistix.LevenbergMarquardt`); it is accepted when
    `value_fn(params + d)` is below `value`, else lambda grows by `increase` and d is
    recomputed, at most `max_trials` times (no step if none is accepted). After an
    accepted step lambda shrinks by `decrease`. Steps that would leave the domain where the
    loss is defined (`value_fn` = inf) are rejected like any other. The state records the
    accepted step's size and its predicted and actual relative reductions of sum(r**2), on
    which `fit` decides convergence (as MINPACK's `lmder` does: `xtol`, `ftol`).

    Kept by hand rather than `optimistix.LevenbergMarquardt`: driven step by step on the
    same tracked residuals (`benchmarks/fit_optimisers.py`), this step reaches the same
    minima in 3-4 times fewer steps and 55-70 % less time (docs/benchmarks.md). Neither
    the scaling of the damping (`scaled=False` does as well) nor its start (lambda = 1
    gives the same steps) explains it; what is left is the update rule, lambda times 0.3
    after every downhill step, where optimistix's trust region grows only after a step
    its model predicted to 1 %. It is also an optax transformation, so `fit` drives it
    like any other optimiser, with the re-tracking of every fold between steps and the
    repair of a lost fold outside jit."""

    def init(params):
        zero, one = jnp.asarray(0.0), jnp.asarray(1.0)
        return _LMState(
            jnp.asarray(damping0), jnp.asarray(0), jnp.asarray(False), zero, zero, zero, one
        )

    def update(updates, state, params=None, *, residuals, jacobian, value, value_fn, **extra):
        A = jacobian.T @ jacobian
        g = jacobian.T @ residuals
        free = jnp.diag(A) > 0  # a frozen parameter's column is zero: d = 0 along it
        diag = jnp.where(free, jnp.diag(A) if scaled else 1.0, 1.0)
        A = A + jnp.diag(jnp.where(free, 0.0, 1.0))

        def direction(lam):
            return -jnp.linalg.solve(A + lam * jnp.diag(diag), g)

        def cond(t: _DampingTrial):
            return ~t.accepted & (t.n_trials < max_trials)

        def body(t: _DampingTrial):
            d = direction(t.damping)
            v = value_fn(params + d)
            accepted = jnp.isfinite(v) & (v < value)
            return _DampingTrial(
                damping=jnp.where(accepted, t.damping, t.damping * increase),
                n_trials=t.n_trials + 1,
                accepted=accepted,
                direction=d,
                value=v,
            )

        first = _DampingTrial(
            damping=state.damping,
            n_trials=jnp.asarray(0),
            accepted=jnp.asarray(False),
            direction=jnp.zeros_like(g),
            value=value,
        )
        t = jax.lax.while_loop(cond, body, first)
        lam, k, accepted, d, v = t.damping, t.n_trials, t.accepted, t.direction, t.value
        ss = jnp.maximum(residuals @ residuals, 1e-300)
        predicted = -(2.0 * g @ d + d @ (jacobian.T @ (jacobian @ d))) / ss
        lam = jnp.where(accepted, jnp.maximum(lam * decrease, 1e-12), lam)
        new = _LMState(
            damping=lam,
            trials=k,
            accepted=accepted,
            predicted=predicted,
            actual=jnp.where(accepted, (value - v) / jnp.maximum(value, 1e-300), 0.0),
            step=jnp.where(accepted, jnp.max(jnp.abs(d)), 0.0),
            reducible=_reducible(jacobian, residuals),
        )
        return jnp.where(accepted, d, 0.0), new

    named = _Named(init, update)
    named.name = (
        f"levenberg_marquardt({damping0!r}, {increase!r}, {decrease!r}, {max_trials!r}"
        + ("" if scaled else ", scaled=False")
        + ")"
    )
    return named


# Levenberg-Marquardt: the residuals' Jacobian comes with every step for free (the step
# computes it by forward mode to form the gradient). `optax.lbfgs()` or first-order
# methods can be passed instead.
DEFAULT_OPTIMIZER = levenberg_marquardt()
_WRAPPED = {}


def _wrapped(optimizer):
    """The optimiser with extra-args support, one object per optimiser so that the jitted
    step (for which it is static) compiles once per optimiser, not once per fit."""
    optimizer = DEFAULT_OPTIMIZER if optimizer is None else optimizer
    key = id(optimizer)
    if key not in _WRAPPED:
        _WRAPPED[key] = (optimizer, optax.with_extra_args_support(optimizer))
    return _WRAPPED[key][1]


def _strong(tree):
    """Strip weak types from an optimiser state (the first update would otherwise change
    them and recompile the step)."""
    return jax.tree_util.tree_map(
        lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype) if eqx.is_array_like(x) else x, tree
    )


def _as_data(data):
    if isinstance(data, HstopData):
        return data
    if isinstance(data, str) or hasattr(data, "__fspath__"):
        return load_hstop_csv(data)
    raise TypeError(
        f"Argument `data` must be a jaxchute.HstopData or a CSV path, got {type(data)}"
    )


def check_free(free):
    free = (free,) if isinstance(free, str) else tuple(free)
    if not free:
        raise ValueError("Argument `free` is empty: name at least one parameter to fit")
    for n in free:
        if n not in _TRANSFORMS:
            raise ValueError(
                f"Argument `free` names {n!r}, which cannot be fitted to H_stop data; choose "
                f"from {', '.join(FITTABLE)} (k sets velocities only)"
            )
    if len(set(free)) != len(free):
        raise ValueError(f"Argument `free` = {free} repeats a name")
    return free


def _solve_all(fixed, params, options, mode):
    """The folds at every data point by `fold_curve` (continuation along the data, the
    bracketing search as the fallback): (u, ok), ok as numpy. (The final check brackets
    every point: `_check_branch`.)"""
    u, ok = _full(fixed, params, options, mode)
    return u, np.asarray(ok)


def _anchor(fixed, params, options, mode):
    """The single-shooting fold (x, theta) at fold_H_switch from which `theta_c`'s chain
    starts, by the fit's own fold program (`_full`, every lane at fold_H_switch: the first
    lane is the bracketing search's, the same as `theta_c`'s own start, and the others
    continue from it at once), so that a fit compiles no theta_stop program for it (about
    11 s of a cold fit); where it fails, at layers 4 and 16 times thinner, as theta_c's own
    start does. Returns (u, H) or None (residual "H": another program; or every try fails)."""
    if not _has_anchor(mode, options):
        return None
    for H_a in anchor_thicknesses(options.fold_H_switch):
        u, ok = _full(np.full(np.shape(fixed), H_a), params, options, mode)
        if bool(np.asarray(ok)[0]):
            return np.asarray(u)[0], H_a
    return None


def _has_anchor(mode, options):
    """Whether a fit of this residual starts theta_c's chain from its own fold program."""
    return mode == "theta" and options.fold_H_switch != float("inf")


def _theta_c(anchor, params, options):
    """`theta_c` of the fitted model, its chain started from the fit's `anchor`."""
    if anchor is None:
        return theta_c(params, options=options)
    H = np.asarray(THETA_C_H, dtype=float)
    return thick_layer_limit(theta_stop_from_anchor(*anchor, H, params, options), H, params)


def _fold_curve_gap(problem: "_Problem", params, u, ok, anchor):
    """Single shooting is trusted only up to `Options.fold_H_switch` (as in `h_stop` and
    `hstop_curve`); the fit's folds are single shooting's at every point. At the points
    beyond it the fold curve's threshold (multiple shooting: theta_stop's chain from the
    anchor with residual "theta", `h_stop` with "H") is computed and compared. At the
    first fitted parameter set of fits/README, H = 75, the bracketing search's fold was
    `ok` and 1.5 deg off. Returns (points beyond, points that differ, largest gap in the
    fit's variable (theta in rad, or log H))."""
    switch = problem.options.fold_H_switch
    u, ok = np.asarray(u), np.asarray(ok) & (np.asarray(problem.weight) > 0)
    fixed = np.asarray(problem.fixed)
    beyond = ok & ((fixed if problem.mode == "theta" else np.exp(u[:, 1])) > switch)
    idx = np.flatnonzero(beyond)
    if idx.size == 0:
        return 0, 0, 0.0
    ref = _fold_curve_values(problem, params, fixed[idx], anchor)
    gap = np.abs(u[idx, 1] - ref)
    differ = ~(gap <= 1e-8 * np.maximum(1.0, np.abs(ref)))  # NaN (no answer) differs
    return idx.size, int(differ.sum()), float(np.max(np.where(np.isnan(gap), np.inf, gap)))


def _fold_curve_values(problem: "_Problem", params, fixed, anchor):
    """The fold curve's theta_stop (rad) at thicknesses `fixed` (residual "theta") or
    log H_stop at angles `fixed` (rad, residual "H"); NaN where it has no answer."""
    options = problem.options
    if problem.mode == "H":
        outs = [h_stop(np.rad2deg(t), params, options=options, throw=False) for t in fixed]
        return np.log(np.array([float(h) for h in outs]))
    if anchor is None:  # theta_stop itself: its own start (or a thinner layer's)
        outs = [
            theta_stop(h, params, options=options, full_output=True, throw=False) for h in fixed
        ]
        good = [o.result == RESULTS.successful for o in outs]
        return np.array(
            [np.deg2rad(float(o.theta_stop_deg)) if g else np.nan for o, g in zip(outs, good)]
        )
    return _chained_theta_stop(anchor, fixed, params, options)


def _chained_theta_stop(anchor, H, params, options):
    """theta_stop (rad; NaN where not successful) at the thicknesses H > fold_H_switch by
    chains from `anchor` of theta_c's length (its stored program), in ascending order."""
    order, n = np.argsort(H), len(THETA_C_H)
    values = np.empty(H.shape)
    for i in range(0, order.size, n):
        chunk = order[i : i + n]
        pad = np.full(n - chunk.size, H[chunk[-1]])  # ascending still
        out = theta_stop_from_anchor(*anchor, np.concatenate([H[chunk], pad]), params, options)
        good = np.asarray(out.result._value) == RESULTS.successful._value
        theta = np.where(good, np.deg2rad(np.asarray(out.theta_stop_deg)), np.nan)
        values[chunk] = theta[: chunk.size]
    return values


@dataclasses.dataclass(frozen=True)
class _Problem:
    """What one fit minimises: the data as the step sees them, the priors, the frozen
    parameters' base values, and the static configuration. `weight` is 0 for a point that
    does not take part (residual "H": no finite H_stop yet)."""

    fixed: jax.Array
    target: jax.Array
    scale: jax.Array
    weight: jax.Array
    base: Params
    prior: jax.Array  # (2, len(FITTABLE)): mean, 1/sigma (0: no prior)
    free: tuple
    optimizer: object
    options: Options
    mode: str

    @property
    def free_mask(self) -> jax.Array:
        return jnp.asarray([float(n in self.free) for n in FITTABLE])

    @property
    def index(self) -> list:
        """Where the free parameters are in z (the order of `free`)."""
        return [FITTABLE.index(n) for n in self.free]

    def step(self, z, opt_state, us, frozen=None):
        """One step; `frozen` (default: the parameters that are not free) stay put."""
        return _step(*self._step_call(z, opt_state, us, frozen))

    def _step_call(self, z, opt_state, us, frozen=None):
        """The arrays and the static configuration of `_step_of`."""
        frozen = 1.0 - self.free_mask if frozen is None else frozen
        arrays = (
            z, opt_state, us, self.fixed, self.target, self.scale, self.weight, self.base,
            self.prior, self.free_mask, frozen,
        )  # fmt: skip
        return arrays, (self.optimizer, self.options, self.mode)

    def prefetch(self, z, opt_state):
        """Start compiling the programs that a fit from z runs (`programs.prefetch`), so
        that they compile side by side while the first runs: the folds, the step and
        (residual "theta") theta_c's chain from the anchor, which a fresh process with
        an empty cache compiled one after the other before (`benchmarks/fit_time.py`)."""
        params = self.params(z)
        args = (self.fixed, params, jnp.asarray(False))
        folds = programs.prefetch("fit_folds", _full_of, args, (self.options, self.mode))
        if folds is None:  # no stored programs: nothing to compile ahead
            return
        us = np.zeros(folds[0].shape, folds[0].dtype)
        programs.prefetch("fit_step", _step_of, *self._step_call(z, opt_state, us))
        if _has_anchor(self.mode, self.options):
            prefetch_theta_stop_from_anchor(us[0], np.asarray(THETA_C_H), params, self.options)

    def params(self, z) -> Params:
        return _unpack(z, self.base, self.free_mask)

    @property
    def n_used(self) -> int:
        return int(np.sum(np.asarray(self.weight) > 0))


@dataclasses.dataclass(frozen=True)
class _Tolerances:
    gtol: float
    ftol: float
    xtol: float


@dataclasses.dataclass
class _Descent:
    """Where a descent stands: the point `z`, the optimiser's state, the tracked folds `us`,
    and how it ended."""

    z: jax.Array
    opt_state: object
    us: jax.Array
    history: list
    converged: bool = False
    message: str = ""
    steps: int = 0
    restarts: int = 0
    repairs: int = 0
    compile_time: float | None = None


def _problem_of(data, free, residual, prior, base, optimizer, options):
    if residual == "theta":
        fixed = jnp.asarray(data.H_stop)
        target = jnp.asarray(data.theta_deg)
        s = data.sigma_theta_deg
        scale = jnp.asarray(s if s is not None else np.ones(len(data)))
    else:
        fixed = jnp.deg2rad(jnp.asarray(data.theta_deg))
        target = jnp.log(jnp.asarray(data.H_stop))
        s = data.sigma_H
        scale = jnp.asarray(s / data.H_stop if s is not None else np.ones(len(data)))
    rows = np.zeros((2, len(FITTABLE)))
    for n, (mean, sigma) in prior.items():
        rows[:, FITTABLE.index(n)] = mean, 1.0 / sigma
    problem = _Problem(
        fixed, target, scale, jnp.ones(len(data)), base, jnp.asarray(rows), free,
        optimizer, options, residual,
    )  # fmt: skip
    return problem, s is not None


def _start(problem: _Problem, data):
    """The folds at the starting parameters, and which points take part."""
    us, ok = _solve_all(problem.fixed, problem.base, problem.options, problem.mode)
    if problem.mode == "theta" and not ok.all():
        i = int(np.argmin(ok))
        raise RuntimeError(
            f"fit: theta_stop failed at the starting parameters for H_stop = {data.H_stop[i]:g}"
        )
    if not ok.any():
        raise RuntimeError("fit: the starting model has a finite H_stop at no data angle")
    return us, jnp.asarray(ok, dtype=float)  # "H": points with H_stop = inf carry no weight


def _lm_verdict(state: _LMState, tol: _Tolerances):
    """MINPACK's tests on an accepted Levenberg-Marquardt step: (converged, message)."""
    if not bool(state.accepted):
        return False, ""
    if float(state.step) <= tol.xtol:
        return True, f"step {float(state.step):.1e} <= xtol (relative change of the parameters)"
    if float(state.predicted) <= tol.ftol and float(state.actual) <= tol.ftol:
        return True, (
            f"predicted and actual relative reductions of chi2 ({float(state.predicted):.1e},"
            f" {float(state.actual):.1e}) <= ftol"
        )
    return False, ""


def _step_verdict(opt_state, loss, gnorm, g0, tol: _Tolerances):
    """After a step: None to go on, else (converged, why it stops). Shared by `fit`'s
    descent and the multi-start lanes.

    With Levenberg-Marquardt: the residuals orthogonal to J's columns (the Gauss-Newton step
    would reduce chi2 by at most `gtol`, relative), MINPACK's step and reduction tests, or
    a vanishing loss; a stop when no damping gives a downhill step (converged only if
    1e3 gtol holds for either gradient test). A gradient small against its initial value
    says less: it depends on the start, and in a flat valley the gradient can be small
    while the Gauss-Newton step would still lower chi2. Other optimisers: the gradient norm
    against its initial value, or a vanishing loss."""
    if loss < 1e-24:
        return True, "loss < 1e-24"
    if not isinstance(opt_state, _LMState):
        if gnorm <= tol.gtol * max(g0, 1.0):
            return True, f"gradient norm {gnorm:.1e} <= gtol x initial"
        return None
    reducible = float(opt_state.reducible)
    if reducible <= tol.gtol:
        return True, (
            f"residuals orthogonal to the Jacobian: the Gauss-Newton step would reduce chi2 "
            f"by {reducible:.1e} (relative) <= gtol"
        )
    converged, why = _lm_verdict(opt_state, tol)
    if converged:
        return True, why
    if not bool(opt_state.accepted):
        small = reducible <= 1e3 * tol.gtol or gnorm <= 1e3 * tol.gtol * max(g0, 1.0)
        return small, (
            f"no downhill step at any damping; gradient norm {gnorm:.1e} ({g0:.1e} at the "
            f"start), Gauss-Newton reducible chi2 {reducible:.1e} (relative)"
        )
    return None


def _descend(problem: _Problem, d: _Descent, frozen, max_steps, tol: _Tolerances, report):
    """Optimiser steps from `d` until a convergence test holds or `max_steps` in all;
    `frozen` (None: the parameters that are not free) stay put.
    A fold lost by the tracking is re-solved from scratch at the current point (a repair)."""
    t0 = time.perf_counter()
    g0, small, last_reset = None, 0, d.steps
    d.converged, d.message = False, f"max_steps = {max_steps} reached"
    for step in range(d.steps + 1, max_steps + 1):
        out = problem.step(d.z, d.opt_state, d.us, frozen)
        if d.compile_time is None:
            jax.block_until_ready(out)
            d.compile_time = time.perf_counter() - t0
        if not bool(out[5]):  # continuation failed somewhere: re-solve every fold here
            params = problem.params(d.z)
            d.us = _solve_all(problem.fixed, params, problem.options, problem.mode)[0]
            out = problem.step(d.z, d.opt_state, d.us, frozen)
            d.repairs += 1
            if not bool(out[5]):
                d.message = f"step {step}: the fold of a data point was lost"
                break
        d.z, d.opt_state, d.us, d.steps = out[0], _strong(out[1]), out[8], step
        loss, gnorm = float(out[3]), float(out[4])
        g0 = gnorm if g0 is None else g0
        d.history.append(loss)
        report(step, loss, gnorm)
        verdict = _step_verdict(d.opt_state, loss, gnorm, g0, tol)
        if verdict is not None:
            d.converged, d.message = verdict
            break
        if isinstance(d.opt_state, _LMState):
            continue
        # other optimisers: a loss that stops moving with a large gradient means a failing
        # line search (curvature pairs spoilt by a jump): restart the optimiser's memory
        if len(d.history) > 1:
            small = small + 1 if abs(d.history[-2] - loss) <= tol.ftol * max(loss, 1e-300) else 0
        if small >= 3:
            if d.restarts < 5 and step - last_reset > 3:
                d.opt_state = _strong(problem.optimizer.init(d.z))
                d.restarts, last_reset, small = d.restarts + 1, step, 0
                continue
            d.converged = gnorm <= 1e3 * tol.gtol * max(g0, 1.0)
            d.message = (
                f"loss stationary to ftol for 3 steps, gradient norm {gnorm:.1e}"
                f" ({g0:.1e} at the start; {d.restarts} optimiser restart(s))"
            )
            break
    return d


def _admit(problem: _Problem, d: _Descent):
    """Residual "H": points without a finite H_stop at the start join the fit once the
    model reaches them. Returns the problem with their weight (None if none joined)."""
    params = problem.params(d.z)
    us_full, ok_full = _solve_all(problem.fixed, params, problem.options, problem.mode)
    new = ok_full & (np.asarray(problem.weight) == 0)
    if not new.any():
        return None
    weight = jnp.asarray((np.asarray(problem.weight) > 0) | new, dtype=float)
    d.us = jnp.where(jnp.asarray(new)[:, None], us_full, d.us)
    return dataclasses.replace(problem, weight=weight)


def _check_branch(problem: _Problem, d: _Descent):
    """The folds at the answer, tracked, and the bracketing solve there: are the tracked
    folds still the stable branch's? Returns the step's output at the answer (residuals
    and Jacobian; its update is discarded) and theta_c."""
    params, options, mode = problem.params(d.z), problem.options, problem.mode
    out = problem.step(d.z, d.opt_state, d.us)
    us_full, ok_full = _full(problem.fixed, params, options, mode, bracket_every_point=True)
    us_full, ok_full = np.asarray(us_full), np.asarray(ok_full)
    anchor = _anchor(problem.fixed, params, options, mode)
    lim = _theta_c(anchor, params, options)
    gap = np.max(np.abs(us_full - np.asarray(out[2])), axis=1)
    switched = ok_full & (gap > 1e-7) & (np.asarray(problem.weight) > 0)
    if switched.any() or not bool(out[5]):
        out = problem.step(d.z, d.opt_state, us_full)
        d.converged = False
        d.message += (
            f"; at {int(switched.sum())} point(s) the stable branch's fold is not the one "
            f"tracked from the start (largest gap {float(np.max(gap[switched], initial=0)):.1e})"
        )
    ok = ok_full | bool(out[5])  # (every weighted point's fold where all_ok; else bracketed)
    n_beyond, n_differ, worst = _fold_curve_gap(problem, params, out[2], ok, anchor)
    if n_differ:
        d.converged = False
        d.message += (
            f"; at {n_differ} of the {n_beyond} point(s) beyond Options.fold_H_switch = "
            f"{options.fold_H_switch:g} single shooting's fold is not the fold curve's "
            f"(largest gap {worst:.1e}): the fit's folds there are not the model's threshold"
        )
    return out, (float(lim.theta_c_deg), float(lim.error_deg))


def _check_prior(prior, free):
    prior = dict(prior or {})
    for n, v in prior.items():
        if n not in free:
            raise ValueError(f"Argument `prior` names {n!r}, which is not free ({free})")
        try:
            mean, sigma = (float(x) for x in v)
        except (TypeError, ValueError):
            raise ValueError(
                f"Argument `prior` of {n!r} must be (mean, sigma), got {v!r}"
            ) from None
        if not (np.isfinite(mean) and np.isfinite(sigma) and sigma > 0):
            raise ValueError(f"Argument `prior` of {n!r}: sigma = {sigma} must be finite, > 0")
        prior[n] = (mean, sigma)
    return prior


def fit(
    data: HstopData | str | os.PathLike,
    params0: Params = Params(),
    free: Sequence[str] = DEFAULT_FREE,
    *,
    residual: str = "theta",
    prior: dict | None = None,
    optimizer: optax.GradientTransformation | None = None,
    max_steps: int = 300,
    gtol: float = 1e-8,
    ftol: float = 1e-10,
    xtol: float = 1e-10,
    intervals: bool = False,
    starts: int | Sequence[Params] | None = None,
    start_factor: float = 3.0,
    seed: int = 0,
    options: Options = Options(),
    progress: bool | Callable = False,
) -> FitResult:
    """Fit the free parameters to H_stop(theta) data by optax minimisation of the mean
    squared weighted residual.

    **Arguments:**

    - `data`: a `jaxchute.HstopData` or the path of a CSV (see `load_hstop_csv`).
    - `params0`: starting parameters; the fields not in `free` stay exactly fixed.
    - `free`: names among `a`, `b`, `beta`, `alpha0`, `z0`. Optimised in transformed
      variables that keep every step in range: log for a, b, z0; log(beta - 1); logit(alpha0).
      Default `("b", "z0")`: what H_stop(theta) data determine. b/a sets theta_inf, the
      angle where H_stop diverges, and z0 the thin-layer end; with a and beta free too,
      both shipped experimental datasets leave a combination of about
      0.4 log a - 0.9 log beta undetermined (one standard error of thousands of per cent)
      and the fit creeps along it without converging. Free more where the data have the
      information (the report's "Combinations the data hardly determine" says whether they
      do), or pass a `prior`.
    - `residual`: `"theta"` (default), theta_stop(H_i) - theta_i in degrees divided by
      `sigma_theta_deg` (1 if absent); or `"H"`, log H_stop(theta_i) - log H_i divided by
      sigma_H/H_i (1 if absent). Points whose model H_stop is infinite at the start (at or
      below its theta_inf) carry no weight until the model reaches them: at convergence the
      full fold solve is repeated and such points, once finite, join the fit, which goes on.
    - `prior`: `{name: (mean, sigma)}`, Gaussian priors on free parameters (in their own
      units): each adds the residual (p - mean)/sigma, so the fit is the maximum a
      posteriori and the errors are the posterior's. The honest way to fit a parameter the
      data hardly determine (see `FitResult.gn_eigenvectors`).
    - `optimizer`: an optax transformation of the unconstrained variables. Its `update`
      receives `value`, `grad`, `value_fn`, `residuals` and `jacobian` as extra arguments.
      Default `DEFAULT_OPTIMIZER`: `levenberg_marquardt()`, suited to a least-squares
      misfit of a few parameters.
      `optax.lbfgs()` or first-order ones such as `optax.adam(1e-2)` work too (slower in
      the long valleys that poorly constrained combinations make).
    - `max_steps`, `gtol`, `ftol`, `xtol`: with Levenberg-Marquardt, converged when the
      full Gauss-Newton step would reduce chi2 by at most `gtol` (relative: the residuals
      are orthogonal to the Jacobian's columns, a scale-free form of MINPACK's gtol), when
      an accepted step changes no parameter by more than `xtol` (relative), when its
      predicted and actual relative reductions of chi2 are both at most `ftol` (MINPACK's
      tests), or when the loss falls below 1e-24. With other optimisers, converged when the
      gradient norm (unconstrained variables) falls below `gtol` times its initial value or
      the loss below 1e-24; a loss that changes by
      less than `ftol` (relative) for three steps restarts the optimiser's state (at most 5
      times), and a stall after that stops the fit, converged only if the gradient fell by
      1e3 gtol. Otherwise it stops after `max_steps`, and the message says which
      combination of parameters was still moving.
    - `intervals`: also compute profile-likelihood intervals (`FitResult.intervals`): for
      each free parameter, where chi2 minimised over the others rises by 1 (scaled as the
      errors are). About ten warm-started fits of a few steps each per parameter. A refit
      whose chi2 is below the minimum found means the descent converged to a local
      minimum (another basin of a flat valley): the fit restarts from that refit (at most
      twice) and its message says so.
    - `starts`: multi-start. An int N: `params0` and N - 1 points drawn around it (each
      free parameter up to `start_factor` times larger or smaller, in its optimiser
      variable; `seed` fixes the draw), or a sequence of `Params` (their free fields; the
      others are `params0`'s). A start where a fold cannot be found is reported as lost
      (infinite loss), unless every start is. All are descended
      together by one batched program (the step under `vmap`); the fit is then refined
      from the best end as usual, and `FitResult.multistart` records where every start
      ended and how far from the best (the report says how many reached it).
    - `progress`: True for a progress bar of the steps on stderr (tqdm), or a callable
      `progress(step, loss, grad_norm)`.

    **Returns:** a `FitResult`; `print(result)` shows its report.
    """
    data = _as_data(data)
    free = check_free(free)
    if residual not in ("theta", "H"):
        raise ValueError(f"Argument `residual` must be 'theta' or 'H', got {residual!r}")
    prior = _check_prior(prior, free)
    base = prepare_params(params0)
    if "beta" in free and float(base.beta) <= 1.0 + 1e-6:
        raise ValueError(
            f"Params.beta = {float(base.beta)} is at its bound 1: start a fit of beta above 1"
        )
    if starts is not None:
        from ._multistart import fit_from_starts  # noqa: PLC0415 (it builds on this module)

        kwargs = dict(
            residual=residual, prior=prior, optimizer=optimizer, max_steps=max_steps,
            gtol=gtol, ftol=ftol, xtol=xtol, intervals=intervals, options=options,
            progress=progress,
        )  # fmt: skip
        return fit_from_starts(data, base, free, starts, start_factor, seed, kwargs)
    optimizer = _wrapped(optimizer)
    report = _progress_fn(progress, max_steps)
    tol = _Tolerances(gtol, ftol, xtol)
    t_start = time.perf_counter()

    problem, absolute_sigma = _problem_of(data, free, residual, prior, base, optimizer, options)
    z = z_of(base, free)
    args = (data, absolute_sigma, prior, intervals, tol, report, max_steps)
    res, lower = _fit_from(problem, z, t_start, *args)
    for _ in range(_PROFILE_RESTARTS):
        if lower is None:
            break
        first_chi2, first_steps = res.chi2, res.n_steps
        res, lower = _fit_from(problem, lower, t_start, *args)
        res = dataclasses.replace(
            res,
            n_steps=first_steps + res.n_steps,
            message=f"{res.message}; restarted from a profile refit below the minimum first"
            f" found (chi2 {first_chi2:.6g} -> {res.chi2:.6g})",
        )
    if isinstance(report, _StepBar):
        report.close()
    return res


_PROFILE_RESTARTS = 2  # a fit whose profiles keep finding lower points says so (its message)


def _fit_from(problem, z, t_start, data, absolute_sigma, prior, intervals, tol, report,
              max_steps):  # fmt: skip
    """The descent from z (folds solved there first), the final check of the branch and
    the result; and the optimiser variables of a profile refit whose chi2 is below the
    minimum found (the descent's minimum was a local one), or None."""
    opt_state = _strong(problem.optimizer.init(z))
    problem.prefetch(z, opt_state)
    us, weight = _start(dataclasses.replace(problem, base=problem.params(z)), data)
    problem = dataclasses.replace(problem, weight=weight)
    d = _Descent(z, opt_state, us, [])
    compile_time = None
    while True:
        d = _descend(problem, d, None, max_steps, tol, report)
        compile_time = d.compile_time if compile_time is None else compile_time
        if problem.mode != "H" or not d.converged or d.steps >= max_steps:
            break
        joined = _admit(problem, d)
        if joined is None:
            break
        problem = joined
        d.opt_state = _strong(problem.optimizer.init(d.z))
    out, (theta_c_deg, theta_c_err) = _check_branch(problem, d)
    return _result(
        problem, d, out, data, absolute_sigma, theta_c_deg, theta_c_err, prior, intervals,
        tol, t_start, compile_time, report,
    )  # fmt: skip


def _result(
    problem, d, out, data, absolute_sigma, theta_c_deg, theta_c_err, prior, intervals, tol,
    t_start, compile_time, report,
):  # fmt: skip
    """The FitResult at the answer: errors from the Gauss-Newton matrix (priors included),
    residuals, the thick-layer limit, and, if asked, profile intervals; and the lower
    point a profile found, if any (see `_fit_from`)."""
    free, params = problem.free, problem.params(d.z)
    all_ok = bool(out[5])
    e = _errors(problem, d, out, len(data), absolute_sigma)
    converged = bool(d.converged and all_ok)
    message = d.message
    if not converged and d.message.startswith("max_steps"):
        message += _still_moving(e)
    model, resid = _model_and_residuals(problem, d, data)
    # theta_c when it was computed, else the bulk bound theta_inf <= theta_c
    theta_inf_deg = float(theta_inf(params))
    limit = theta_c_deg if np.isfinite(theta_c_deg) else theta_inf_deg
    unreachable = data.theta_deg <= limit
    if problem.mode == "H":
        unreachable = unreachable | ~np.isfinite(model)
    found, curves, lower = {}, {}, None
    if intervals:
        from ._profile import profile_intervals  # noqa: PLC0415 - it imports this module

        bar = _ProfileBar() if isinstance(report, _StepBar) else None
        found, curves, lower = profile_intervals(
            problem, d, e.sd, e.chi2 + e.prior_chi2, e.s2, tol, bar
        )
        if bar is not None:
            bar.close()
    result = FitResult(
        params=params,
        free=free,
        residual=problem.mode,
        loss_history=np.asarray(d.history),
        stderr={n: float(v) for n, v in zip(free, e.sd)},
        correlation=e.correlation,
        gn_eigenvalues=e.eigval,
        gn_eigenvectors=e.eigvec,
        residuals=resid,
        model=model,
        unreachable=unreachable,
        converged=converged,
        message=message,
        n_steps=d.steps,
        n_restarts=d.restarts,
        n_repairs=d.repairs,
        wall_time=time.perf_counter() - t_start,
        compile_time=float(compile_time or 0.0),
        misfit_rms=float(np.sqrt(np.nanmean(resid**2))),
        chi2=e.chi2,
        theta_c_deg=float(theta_c_deg),
        theta_c_error_deg=float(theta_c_err),
        theta_inf_deg=theta_inf_deg,
        data=data,
        prior=prior,
        prior_chi2=e.prior_chi2,
        absolute_sigma=absolute_sigma,
        intervals=found,
        profiles=curves,
    )
    return result, lower


@dataclasses.dataclass(frozen=True)
class _Errors:
    """chi2 (the data's and the priors'), the variance scale s2, standard errors and
    correlations from the Gauss-Newton matrix, and its eigen-decomposition in relative
    parameters (the data's rows alone: what they determine)."""

    chi2: float
    prior_chi2: float
    s2: float
    sd: np.ndarray
    correlation: np.ndarray
    eigval: np.ndarray
    eigvec: np.ndarray
    free: tuple


def _errors(problem: _Problem, d: _Descent, out, n_data, absolute_sigma) -> _Errors:
    idx, r = problem.index, np.asarray(out[6])
    J = np.asarray(out[7])[:, idx] / np.asarray(_dphys_dz(d.z))[None, idx]  # d r / d param
    params = problem.params(d.z)
    phys = np.array([float(getattr(params, n)) for n in problem.free])
    chi2 = float(np.sum(r[:n_data] ** 2))
    dof = problem.n_used - len(problem.free)
    s2 = 1.0 if absolute_sigma else (chi2 / dof if dof > 0 else np.nan)
    cov = np.linalg.pinv(J.T @ J) * s2
    sd = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = cov / np.outer(sd, sd)
    J_rel = J[:n_data] * phys[None, :]
    eigval, eigvec = np.linalg.eigh(J_rel.T @ J_rel)
    prior_chi2 = float(np.sum(r[n_data:] ** 2))
    return _Errors(chi2, prior_chi2, s2, sd, correlation, eigval, eigvec, problem.free)


def _still_moving(e: _Errors) -> str:
    """What a fit stopped by max_steps was doing, and what to do about it."""
    with np.errstate(divide="ignore", invalid="ignore"):
        spread = float(np.sqrt(e.s2 / e.eigval[0]))  # one standard error along it, relative
    text = "; still moving along " + _direction(e.eigval, e.eigvec, e.free)
    if spread > 1.0:
        return text + (
            f", which the data do not determine (+-{100 * spread:.3g}% at one standard"
            " error): fix one of these parameters or give it a `prior`"
        )
    return text + ": raise max_steps"


def _model_and_residuals(problem: _Problem, d: _Descent, data):
    """theta_stop(H_i) in degrees and model - data, or H_stop(theta_i) and log residuals."""
    model = np.asarray(d.us)[:, 1]
    if problem.mode == "theta":
        model = np.rad2deg(model)
        return model, model - data.theta_deg
    model = np.where(np.asarray(problem.weight) > 0, np.exp(model), np.inf)
    resid = np.where(np.isfinite(model), np.log(model) - np.log(data.H_stop), np.nan)
    return model, resid


def _direction(eigval, eigvec, free):
    """The weakest Gauss-Newton direction, in words."""
    v = eigvec[:, 0] * np.sign(eigvec[np.argmax(np.abs(eigvec[:, 0])), 0])
    terms = " ".join(f"{c:+.2f} log {n}" for c, n in zip(v, free) if abs(c) >= 0.05)
    return f"({terms}; Gauss-Newton eigenvalue {eigval[0]:.1e} of {eigval[-1]:.1e})"


class _StepBar:
    """A progress bar of the optimiser's steps on stderr (tqdm: rate and ETA to max_steps,
    the loss and gradient norm beside it)."""

    def __init__(self, max_steps):
        from tqdm import tqdm

        self.bar = tqdm(total=max_steps, desc="[jaxchute fit]", unit="step", file=sys.stderr)

    def __call__(self, step, loss, gnorm):
        self.bar.update(step - self.bar.n)
        self.bar.set_postfix_str(f"loss {loss:.3e} |grad| {gnorm:.1e}")

    def close(self):
        self.bar.close()


class _ProfileBar:
    """The profiles' progress on stderr, beside the steps' bar: refits done (each a short
    fit of up to 40 steps; how many a profile needs is not known in advance), the
    parameter being profiled beside them."""

    def __init__(self):
        from tqdm import tqdm

        self.bar = tqdm(desc="[jaxchute profiles]", unit=" refits", file=sys.stderr)

    def __call__(self, name):
        self.bar.set_postfix_str(name, refresh=False)
        self.bar.update(1)

    def close(self):
        self.bar.close()


def _progress_fn(progress, max_steps):
    if callable(progress):
        return progress
    if not progress:
        return lambda *a: None
    return _StepBar(max_steps)
