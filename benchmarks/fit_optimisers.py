"""The least-squares step of `jc.fit`: its own Levenberg-Marquardt against optimistix's,
on the same problems in one run.

    python benchmarks/fit_optimisers.py [--out benchmarks/results/fit_optimisers.json]

Both minimise the same residuals: every data point's fold tracked from the folds of the
last accepted parameters (`_fit._tracked`), with the implicit function theorem's Jacobian.
jaxchute's LM runs twice: as `jc.fit` itself (with its full-solve repairs and final branch
check), and as its optax step alone in the same bare loop as optimistix's (the fair
comparison of the two steps).
optimistix's `LevenbergMarquardt` is driven through its init / step / terminate interface,
one jitted step per call, the folds passed on as `args` from each accepted point (its
`aux`); a trial point whose tracking fails gets residuals of 1e6, which its trust region
rejects. Both bare loops run twice more with every trial point's folds tracked from their
linear prediction u + (du/dy)(y - y_accepted), as `jc.fit` does since b19d998 (du/dy comes
with jaxchute's Jacobian; optimistix's driver computes it by one more forward pass per
step, outside optimistix). Problems: noise-free data made by the tests' independent
oracle at (a, b, beta, z0) = (1.5, 0.09, 1.8, 0.8), all four free, from the paper's
parameters; and the two
experimental laws with b and z0 free. Reported: steps, wall time after compilation (each
solver runs twice, the second timed), chi2, and for the synthetic set the largest relative
error of the parameters.
"""

import argparse
import json
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optimistix as optx  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute import _fit  # noqa: E402
from jaxchute._inputs import prepare_params  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
FITS = os.path.join(HERE, "..", "fits")
TRUTH = dict(a=1.5, b=0.09, beta=1.8, alpha0=0.05, z0=0.8)


def _oracle_data():
    sys.path.insert(0, os.path.join(HERE, "..", "tests"))
    import oracle  # noqa: PLC0415

    H = jc.load_hstop_csv(os.path.join(FITS, "synthetic_jaxchute.csv")).H_stop
    theta = [np.rad2deg(oracle.theta_stop(float(h), TRUTH)[1]) for h in H]
    return jc.HstopData(np.array(theta), H, name="noise-free (oracle)")


class _Problem:
    """One problem's residuals, start and compiled steps, built once and shared by both
    timed runs (each loop's first run compiles; the second is timed)."""

    def __init__(self, data, params0, free):
        base = prepare_params(params0)
        problem, _ = _fit._problem_of(data, free, "theta", {}, base, None, jc.Options())
        us, weight = _fit._start(problem, data)
        self.problem = _fit.dataclasses.replace(problem, weight=weight)
        self.data, self.params0, self.free = data, params0, free
        self.y0 = jnp.stack([_fit._TRANSFORMS[n][0](getattr(base, n)) for n in free])
        self.us0 = us
        self.fn = self._residuals
        self._optimistix_steps = self._ours_steps = self._slope = None

    def _folds(self, y, start):
        p = self.problem
        z = jnp.zeros(len(_fit.FITTABLE)).at[jnp.asarray(p.index)].set(y)
        return _fit._tracked(p.params(z), start, p.fixed, p.options, "theta")

    def _residuals(self, y, args):
        """Residuals at y, the folds tracked from `us` + dU (y - y_ref) (args; dU = 0: from
        `us` itself), 1e6 where the tracking fails; aux: the folds and whether all were."""
        us, y_ref, dU = args
        u, ok = self._folds(y, us + dU @ (y - y_ref))
        r, all_ok = _fit._weighted(u, ok, self.problem.target, self.problem.scale,
                                   self.problem.weight, "theta")  # fmt: skip
        return jnp.where(all_ok, r, 1e6), (u, all_ok)

    def args(self, us, y=None, predicted=False):
        """The residuals' args at the accepted point y with folds `us`: with `predicted`,
        du/dy there (one forward pass, as `jc.fit`'s step gets with its Jacobian)."""
        y = self.y0 if y is None else y
        if not predicted:
            return us, y, jnp.zeros(us.shape + y.shape)
        if self._slope is None:
            self._slope = eqx.filter_jit(
                lambda y_, us_: jax.jacfwd(lambda v: self._folds(v, us_)[0])(y_)
            )
        return us, y, self._slope(y, us)

    def params_at(self, y):
        z = jnp.zeros(len(_fit.FITTABLE)).at[jnp.asarray(self.problem.index)].set(y)
        return self.problem.params(z)

    def optimistix_steps(self, solver):
        if self._optimistix_steps is None:
            fn = self.fn
            step = eqx.filter_jit(lambda y, s, us: solver.step(fn, y, us, {}, s, frozenset()))
            done = eqx.filter_jit(lambda y, s, us: solver.terminate(fn, y, us, {}, s, frozenset()))
            self._optimistix_steps = step, done
        return self._optimistix_steps

    def ours_steps(self, opt, predicted=False):
        if self._ours_steps is None:
            self._ours_steps = {}
        key = (opt.name, predicted)
        if key not in self._ours_steps:
            fn = self.fn

            @eqx.filter_jit
            def step(y, state, us):
                def residuals(y_):
                    r, (u, ok) = fn(y_, self.args(us))
                    return (r, u), (r, u, ok)

                (J, dU), (r, u, _) = jax.jacfwd(residuals, has_aux=True)(y)
                # with `predicted`, trial points start from u + dU (y_ - y), as in `jc.fit`
                args = (u, y, dU) if predicted else (us, y, jnp.zeros_like(dU))
                value_fn = lambda y_: jnp.sum(fn(y_, args)[0] ** 2)  # noqa: E731
                value, g = jnp.sum(r**2), 2.0 * J.T @ r
                upd, state = opt.update(
                    g, state, y, residuals=r, jacobian=J, value=value, value_fn=value_fn
                )
                y_new = y + upd
                _, (us_new, ok) = fn(y_new, args)  # the folds at the new point (the accepted one)
                return y_new, state, us_new, ok, value, jnp.linalg.norm(g)

            self._ours_steps[key] = step
        return self._ours_steps[key]


_PROBLEMS = {}


def _problem(data, params0, free):
    key = (data.name, free)
    if key not in _PROBLEMS:
        _PROBLEMS[key] = _Problem(data, params0, free)
    return _PROBLEMS[key]


def _optimistix(data, params0, free, max_steps=300, tol=1e-10, predicted=False):
    pb = _problem(data, params0, free)
    solver = optx.LevenbergMarquardt(rtol=tol, atol=tol)
    fn, y = pb.fn, pb.y0
    args = pb.args(pb.us0, y, predicted)
    f_struct, aux_struct = jax.eval_shape(lambda: fn(y, args))
    state = solver.init(fn, y, args, {}, f_struct, aux_struct, frozenset())
    step, done = pb.optimistix_steps(solver)
    history = []
    for n in range(1, max_steps + 1):
        y, state, _ = step(y, state, args)
        # the folds at the accepted point (and, `predicted`, their slope there)
        args = pb.args(state.aux[0], y, predicted)
        history.append(float(jnp.sum(state.f_info.residual**2)))  # chi2 there
        stop, result = done(y, state, args)
        if bool(stop):
            break
    r, _ = fn(y, args)
    ok = bool(stop) and bool(result == optx.RESULTS.successful)
    return pb.params_at(y), n, float(jnp.sum(r**2)), ok, history


def _optimistix_predicted(data, params0, free):
    """The same, every trial point's folds tracked from their linear prediction."""
    return _optimistix(data, params0, free, predicted=True)


def _ours_bare(data, params0, free, max_steps=300, scaled=True, damping0=1e-3, predicted=False):
    """jaxchute's `levenberg_marquardt()` step in the same loop as optimistix's: one jitted
    step per call on the same residuals, the folds passed on from each accepted point,
    `fit`'s stopping tests (its defaults), and no repairs or final check (a lost fold ends
    the loop, not converged)."""
    pb = _problem(data, params0, free)
    opt = _fit.levenberg_marquardt(damping0, scaled=scaled)
    tol = _fit._Tolerances(gtol=1e-8, ftol=1e-10, xtol=1e-10)
    step = pb.ours_steps(opt, predicted)
    y, us, state, g0, ok, history = pb.y0, pb.us0, opt.init(pb.y0), None, False, []
    for n in range(1, max_steps + 1):
        y, state, us, tracked, value, gnorm = step(y, state, us)
        if not bool(tracked):
            break
        history.append(float(value))  # chi2 at the point this step started from
        g0 = float(gnorm) if g0 is None else g0
        verdict = _fit._step_verdict(state, float(value), float(gnorm), g0, tol)
        if verdict is not None:
            ok = verdict[0]
            break
    r, _ = pb.fn(y, pb.args(us, y))
    return pb.params_at(y), n, float(jnp.sum(r**2)), ok, history[1:] + [float(jnp.sum(r**2))]


def _ours_predicted(data, params0, free):
    """The same, every trial point's folds tracked from their linear prediction (`jc.fit`
    since b19d998)."""
    return _ours_bare(data, params0, free, predicted=True)


def _ours_levenberg(data, params0, free):
    """The same, with the damping lambda I (Levenberg's, as optimistix's) instead of
    lambda diag(J^T J): what the scaling is worth."""
    return _ours_bare(data, params0, free, scaled=False)


def _ours_damped_start(data, params0, free):
    """The same, started at lambda = 1 (optimistix's first trust region): what the start of
    the damping schedule is worth."""
    return _ours_bare(data, params0, free, damping0=1.0)


def _ours(data, params0, free):
    r = jc.fit(data, params0, free)
    scale = r.chi2 / r.loss_history[-1]  # loss_history: chi2 / n_weighted, before each step
    return r.params, r.n_steps, r.chi2, r.converged, [v * scale for v in r.loss_history[1:]]


def _run(fn, *args):
    fn(*args)  # compilation
    t = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(HERE, "results", "fit_optimisers.json"))
    args = ap.parse_args()
    problems = [
        ("noise-free (oracle), a,b,beta,z0", _oracle_data(), ("a", "b", "beta", "z0")),
        (
            "forterre_pouliquen_2003, b,z0",
            jc.load_hstop_csv(os.path.join(FITS, "forterre_pouliquen_2003_glass.csv")),
            ("b", "z0"),
        ),
        (
            "pouliquen_forterre_2002, b,z0",
            jc.load_hstop_csv(os.path.join(FITS, "pouliquen_forterre_2002_glass.csv")),
            ("b", "z0"),
        ),
    ]
    rows = []
    for name, data, free in problems:
        for solver, fn in (
            ("jaxchute fit (LM)", _ours),
            ("jaxchute LM step, bare loop", _ours_bare),
            ("jaxchute LM step, Levenberg's lambda I, bare loop", _ours_levenberg),
            ("jaxchute LM step, first lambda 1, bare loop", _ours_damped_start),
            ("optimistix LM, bare loop", _optimistix),
            ("jaxchute LM step, predicted folds, bare loop", _ours_predicted),
            ("optimistix LM, predicted folds, bare loop", _optimistix_predicted),
        ):
            (params, steps, chi2, ok, history), wall = _run(fn, data, jc.Params(), free)
            # the first step after which chi2 is within 1e-9 (relative) of the final
            # value, or below 1e-20 (noise-free data): reaching the minimum, as against
            # the steps its stopping test takes to say so
            close = [c <= max(chi2 * (1 + 1e-9), 1e-20) for c in history]
            reached = 1 + close.index(True) if True in close else None
            err = None
            if name.startswith("noise-free"):
                err = max(abs(float(getattr(params, n)) / TRUTH[n] - 1) for n in free)
            row = dict(problem=name, solver=solver, steps=steps, steps_to_minimum=reached,
                       wall_s=wall, chi2=chi2,
                       converged=ok, max_rel_error=err,
                       params={n: float(getattr(params, n)) for n in free})  # fmt: skip
            rows.append(row)
            print(json.dumps(row), flush=True)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
