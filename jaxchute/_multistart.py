"""Multi-start: several starting points of one fit descended together, in one batched
program (the fit step under `vmap`), the best kept and the others' distance from it
reported.

Why: H_stop data leave long, curved valleys (a and beta, or a and b, trade against each
other), and a local optimiser can stop at a different point of a valley, or in another
valley, depending on where it starts. Whether the answer depends on the start is a
property of the data and the model, and the report should say it. The lanes of the
batched step share every compiled program; a lane that has converged is held where it is
while the others go on.
"""

import dataclasses
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _programs as programs
from ._fit import (
    _TRANSFORMS,
    FITTABLE,
    _problem_of,
    _solve_all,
    _start,
    _step_of,
    _step_verdict,
    _strong,
    _Tolerances,
    _wrapped,
    fit,
    z_of,
)
from ._inputs import prepare_params

SAME = 1e-3  # an end within this relative distance of the best (every free parameter)...
SAME_CHI2 = 1e-6  # ...and this relative chi2 reached the same minimum


@dataclasses.dataclass(frozen=True)
class MultiStart:
    """The descents of a multi-start fit (`fit(..., starts=N)`).

    - `starts`, `ends`: (N, n_free) values of the free parameters (the order of `free`)
      where each descent started and where it stopped;
    - `loss`: (N,) the loss at each end (inf for a descent that lost a fold);
    - `converged`: (N,) whether each met a convergence test;
    - `best`: the index of the lowest loss, from which the reported fit was refined;
    - `distance`: (N,) the largest |log(end / best end)| over the free parameters;
    - `same`: (N,) whether each end is the best one (within 1e-3 relative in every free
      parameter and 1e-6 relative in the loss)."""

    free: tuple
    starts: np.ndarray
    ends: np.ndarray
    loss: np.ndarray
    converged: np.ndarray
    best: int
    distance: np.ndarray
    same: np.ndarray
    wall_time: float

    def to_dict(self) -> dict:
        return {
            "free": list(self.free),
            "starts": self.starts.tolist(),
            "ends": self.ends.tolist(),
            "loss": [float(x) for x in self.loss],
            "converged": self.converged.tolist(),
            "best": self.best,
            "distance": self.distance.tolist(),
            "same": self.same.tolist(),
            "wall_time_s": self.wall_time,
        }


def draw_starts(z0, free, n, factor, seed):
    """`n` starting points: z0 itself, then z0 moved by a uniform draw within +-log(factor)
    in each free parameter's optimiser variable (log a, log b, log(beta - 1), logit alpha0,
    log z0): each parameter up to `factor` times larger or smaller."""
    rng = np.random.default_rng(seed)
    mask = np.array([n_ in free for n_ in FITTABLE], dtype=float)
    shift = rng.uniform(-np.log(factor), np.log(factor), size=(n - 1, len(FITTABLE)))
    return jnp.concatenate([jnp.asarray(z0)[None], z0[None] + jnp.asarray(shift * mask)])


def _batched_of(z, opt_state, us, weight, fixed, target, scale, base, prior, free_mask,
                frozen, optimizer, options, mode):  # fmt: skip
    def one(z, opt_state, us, weight):
        return _step_of(
            z, opt_state, us, fixed, target, scale, weight, base, prior, free_mask, frozen,
            optimizer, options, mode,
        )  # fmt: skip

    return jax.vmap(one)(z, opt_state, us, weight)


_batched_jit = eqx.filter_jit(_batched_of)


def _batched_step(problem, z, opt_state, us, weight):
    frozen = 1.0 - problem.free_mask
    arrays = (z, opt_state, us, weight, problem.fixed, problem.target, problem.scale,
              problem.base, problem.prior, problem.free_mask, frozen)  # fmt: skip
    static = (problem.optimizer, problem.options, problem.mode)
    return programs.run("fit_multistart_step", _batched_of, _batched_jit, arrays, static)


@dataclasses.dataclass
class _Lanes:
    """Where the batched descent stands, per lane: the point, optimiser state, tracked
    folds and weights; whether it still moves, has converged, has just been repaired (its
    folds re-solved from scratch) or lost a fold for good; its loss and first gradient
    norm."""

    z: jax.Array
    opt_state: object
    us: jax.Array
    weight: jax.Array
    active: np.ndarray
    converged: np.ndarray
    repaired: np.ndarray
    lost: np.ndarray
    loss: np.ndarray
    g0: np.ndarray


def _lane(tree, i):
    return jax.tree_util.tree_map(lambda x: x[i], tree)


def _initial_lanes(problem, data, zs, optimizer):
    """The folds at each start (the unbatched program of `fit`). A start where a fold
    cannot be found is a lane lost from the outset; if every start is, the error of the
    first is raised."""
    us, weights, lost, first_error = [], [], [], None
    for z in zs:
        try:
            u, w = _start(dataclasses.replace(problem, base=problem.params(z)), data)
            lost.append(False)
        except RuntimeError as e:
            first_error = first_error or e
            u, w = jnp.zeros((len(data), 2)), jnp.zeros(len(data))
            lost.append(True)
        us.append(u)
        weights.append(w)
    lost = np.array(lost)
    if lost.all():
        raise first_error
    n = len(zs)
    return _Lanes(
        zs, _strong(jax.vmap(optimizer.init)(zs)), jnp.stack(us), jnp.stack(weights),
        ~lost, np.zeros(n, bool), np.zeros(n, bool), lost, np.full(n, np.inf),
        np.full(n, np.nan),
    )  # fmt: skip


def _verdict(lanes, i, loss, gnorm, tol):
    """(stop, converged) for lane i after a step, as `fit`'s descent decides."""
    verdict = _step_verdict(_lane(lanes.opt_state, i), loss, gnorm, lanes.g0[i], tol)
    return (False, False) if verdict is None else (True, verdict[0])


def _update(lanes, out, tol):
    """Take the batched step into the lanes that still move and whose folds were all
    tracked; test each. Returns the lanes whose tracking lost a fold."""
    tracked = np.asarray(out[5])
    moved = lanes.active & tracked
    mask = jnp.asarray(moved)

    def where(new, old):
        return jnp.where(mask.reshape((-1,) + (1,) * (jnp.ndim(new) - 1)), new, old)

    lanes.z = where(out[0], lanes.z)
    lanes.opt_state = _strong(jax.tree_util.tree_map(where, out[1], lanes.opt_state))
    lanes.us = where(out[8], lanes.us)
    loss, gnorm = np.asarray(out[3]), np.asarray(out[4])
    lanes.repaired &= ~moved  # a repair holds once its lane steps again
    for i in np.flatnonzero(moved):
        lanes.loss[i] = loss[i]
        lanes.g0[i] = gnorm[i] if np.isnan(lanes.g0[i]) else lanes.g0[i]
        stop, converged = _verdict(lanes, i, loss[i], gnorm[i], tol)
        lanes.active[i], lanes.converged[i] = not stop, converged
    return np.flatnonzero(lanes.active & ~tracked)


def _repair(problem, lanes, failed):
    """A lane that lost a fold: its folds re-solved from scratch (as `fit` repairs);
    stopped, and lost, if that fails or the next step loses a fold again."""
    for i in failed:
        u, ok = _solve_all(problem.fixed, problem.params(lanes.z[i]), problem.options,
                              problem.mode)  # fmt: skip
        if lanes.repaired[i] or not ok[np.asarray(lanes.weight[i]) > 0].all():
            lanes.active[i], lanes.lost[i], lanes.loss[i] = False, True, np.inf
        else:
            lanes.us, lanes.repaired[i] = lanes.us.at[i].set(u), True


def descend(problem, data, zs, optimizer, max_steps, tol, progress):
    """Every start of `zs` descended by the batched step until each has stopped (a
    convergence test, no downhill step, a lost fold) or `max_steps` is reached."""
    from tqdm import tqdm

    lanes = _initial_lanes(problem, data, zs, optimizer)
    bar = tqdm(total=max_steps, desc="[jaxchute fit, multi-start]", unit="step",
               disable=not progress, file=sys.stderr)  # fmt: skip
    for _ in range(max_steps):
        out = _batched_step(problem, lanes.z, lanes.opt_state, lanes.us, lanes.weight)
        _repair(problem, lanes, _update(lanes, out, tol))
        bar.update(1)
        bar.set_postfix_str(f"best loss {np.min(lanes.loss):.3e}, {lanes.active.sum()} moving")
        if not lanes.active.any():
            break
    bar.close()
    return lanes


def summary(problem, zs, lanes, wall_time):
    """The `MultiStart` record of the descents (free parameters in the order of `free`)."""
    idx = problem.index

    def values(z):
        return np.array([[float(_TRANSFORMS[FITTABLE[j]][1](row[j])) for j in idx] for row in z])

    starts, ends = values(np.asarray(zs)), values(np.asarray(lanes.z))
    loss = np.where(lanes.lost, np.inf, lanes.loss)
    best = int(np.argmin(loss))
    distance = np.max(np.abs(np.log(ends / ends[best])), axis=1)
    close = np.abs(loss - loss[best]) <= SAME_CHI2 * max(loss[best], 1e-300)
    return MultiStart(problem.free, starts, ends, loss, lanes.converged.copy(), best,
                      distance, (distance <= SAME) & close, wall_time)  # fmt: skip


def _starting_points(base, free, starts, factor, seed):
    if isinstance(starts, int):
        if starts < 2:
            raise ValueError(f"Argument `starts` = {starts} must be >= 2 (or a list of Params)")
        if not factor > 1.0:
            raise ValueError(f"Argument `start_factor` = {factor} must be > 1")
        return draw_starts(z_of(base, free), free, starts, factor, seed)
    starts = [prepare_params(p) for p in starts]
    if not starts:
        raise ValueError("Argument `starts` is empty: give at least one Params")
    return jnp.stack([z_of(p, free) for p in starts])


def fit_from_starts(data, base, free, starts, factor, seed, kwargs):
    """`fit(..., starts=...)`: every start descended by the batched step, then the usual
    fit (errors, intervals, the final check of the branch) refined from the best end."""
    t0 = time.perf_counter()
    zs = _starting_points(base, free, starts, factor, seed)
    optimizer = _wrapped(kwargs["optimizer"])
    problem, _ = _problem_of(
        data, free, kwargs["residual"], kwargs["prior"], base, optimizer, kwargs["options"]
    )
    tol = _Tolerances(kwargs["gtol"], kwargs["ftol"], kwargs["xtol"])
    progress = bool(kwargs["progress"])
    lanes = descend(problem, data, zs, optimizer, kwargs["max_steps"], tol, progress)
    record = summary(problem, zs, lanes, time.perf_counter() - t0)
    res = fit(data, problem.params(lanes.z[record.best]), free, **kwargs)
    return dataclasses.replace(res, multistart=record, wall_time=res.wall_time + record.wall_time)
