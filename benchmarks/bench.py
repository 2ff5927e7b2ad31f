"""Speed against error, the scipy baseline side by side, and scaling.

Run as `python benchmarks/bench.py [--quick] --out DIR` (the benchmark is not part of the
installed package: it imports jaxchute's private functions and the scipy baseline).
Everything is timed after compilation (a first call compiles; the medians of the next calls
are reported), errors are measured against a reference solution, and every baseline ratio
comes from the same run. Worker subprocesses
(`python benchmarks/bench.py --worker NAME JSON`) measure what needs a fresh process: cold and warm
compile times, peak memory, and sharding over two forced host devices.
"""

import csv
import functools
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

SOLVERS = ("Tsit5", "Dopri5", "Dopri8", "Kvaerno5")
FULL_RTOLS = (1e-4, 1e-6, 1e-8, 1e-10, 1e-12)
REFERENCE = ("Dopri8", 1e-13)  # the reference: the most accurate solver, tightest tolerance
TASKS = ("solve", "h_stop", "h_stop_grad", "hstop_curve", "phase_diagram", "phase_diagram_mixed")
BATCH_TASKS = ("phase_diagram", "phase_diagram_mixed")  # timed per point
# the accuracy at which jaxchute and scipy are compared, per task (relative error)
TARGET_ERROR = {
    "solve": 1e-8,
    "h_stop": 1e-8,
    "h_stop_grad": 1e-6,
    "hstop_curve": 1e-8,
    "phase_diagram": 1e-8,
    "phase_diagram_mixed": 1e-8,
}
SOLVE_POINT = (40.0, 22.5)  # four steady states, one stable
HSTOP_ANGLE = 22.0
GRAD_NAMES = ("theta_deg", "a", "b", "beta", "alpha0", "z0")


def _progress(msg):
    sys.stderr.write(f"[bench] {msg}\n")
    sys.stderr.flush()


def _median_time(f, n):
    ts = []
    out = None
    for _ in range(n):
        t0 = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), out


def _options(jc, solver, rtol):
    import diffrax as dfx

    return jc.Options(solver=getattr(dfx, solver)(), rtol=rtol, atol=rtol * 1e-2)


def _curve_angles(n):
    return np.linspace(20.6, 30.0, n)


def _batch_points(n, seed=0):
    """A phase-diagram batch: H in [2, 40], theta in [19.5, 32] deg (flowing and jammed)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(2.0, 40.0, n), rng.uniform(19.5, 32.0, n)


# near-threshold points of the mixed batch: theta_stop(H) + offset, at these thicknesses
NEAR_H = (5.0, 12.0, 25.0, 38.0, 60.0, 120.0, 250.0, 400.0)
NEAR_OFFSETS_DEG = (0.02, -0.02, 0.2, -0.2)


@functools.lru_cache  # the jaxchute task and the scipy baseline share one batch
def _mixed_points(jc, n_scipy, quick, seed=1):
    """The batch a phase-diagram scan of a user meets: thin layers (H 2-40, theta 19.5-32
    deg), thick ones (H 40-400, log-uniform, theta 20-30 deg) and points close to the
    threshold (theta_stop(H) +- 0.02 and 0.2 deg at H = 5 ... 400, from jaxchute's own
    theta_stop: they are inputs here, and the verdict at each is checked against the
    reference). The first `n_scipy` points are a mix of the three kinds (scipy's loop is
    timed on those). Returns (H, theta_deg, kind), kind one of `MIXED_KINDS` per point."""
    rng = np.random.default_rng(seed)
    n_rand = 4 if quick else 24
    thin = [rng.uniform(2.0, 40.0, n_rand), rng.uniform(19.5, 32.0, n_rand)]
    thick = [
        np.exp(rng.uniform(np.log(40.0), np.log(400.0), n_rand)),
        rng.uniform(20.0, 30.0, n_rand),
    ]
    H_near = np.array(NEAR_H[::2] if quick else NEAR_H)
    th_stop = np.array([float(jc.theta_stop(h, jc.Params(), throw=False)) for h in H_near])
    offsets = np.array(NEAR_OFFSETS_DEG[:2] if quick else NEAR_OFFSETS_DEG)
    near = [np.repeat(H_near, len(offsets)), (th_stop[:, None] + offsets[None, :]).ravel()]
    near_order = rng.permutation(len(near[0]))
    near = [near[0][near_order], near[1][near_order]]
    kinds = [thin, thick, near]
    for k, kd in enumerate(kinds):
        kd.append(np.full(len(kd[0]), MIXED_KINDS[k]))
    first = [[], [], []]
    for i in range(n_scipy):  # round robin over the kinds
        kind = kinds[i % 3]
        j = i // 3
        for c in range(3):
            first[c].append(kind[c][j])
    taken = [(n_scipy - k + 2) // 3 for k in range(3)]
    rest = [np.concatenate([kd[c][t:] for kd, t in zip(kinds, taken)]) for c in range(3)]
    return tuple(np.concatenate([np.asarray(first[c]), rest[c]]) for c in range(3))


MIXED_KINDS = ("thin", "thick", "near threshold")


def _mixed_per_kind(jc, quick, n_rep):
    """Default options, per kind of point of the mixed batch: each kind alone (its own
    batch, so its own program: a thin-only batch compiles no multiple shooting), the
    batched solve alone and with the second look (which runs at jammed points only)."""
    H, th, kind = _mixed_points(jc, _n_scipy_points("phase_diagram_mixed", quick), quick)
    out = {}
    for name in MIXED_KINDS:
        sel = kind == name
        n = int(sel.sum())

        def solve(look, sel=sel, n=n):
            pd = jc.phase_diagram(H[sel], th[sel], jc.Params(), chunk_size=n, second_look=look)
            return np.asarray(pd.flowing), np.asarray(pd.tH)

        solve(False)  # compile
        t_solve, (flowing, _) = _median_time(lambda: solve(False), n_rep)
        solve(True)  # compile the second look's programs
        t_look, _ = _median_time(lambda: solve(True), n_rep)
        out[name] = {
            "points": n,
            "jammed": int(n - flowing.sum()),
            "solve_per_point_s": t_solve / n,
            "with_second_look_per_point_s": t_look / n,
        }
        _progress(
            f"phase_diagram_mixed, {name} alone ({n} points, {n - int(flowing.sum())} "
            f"jammed): {t_solve / n * 1e3:.1f} ms per point, "
            f"{t_look / n * 1e3:.1f} ms with the second look"
        )
    return out


def _batch_size(task, quick):
    """Points in the jaxchute batch of a batch task (scipy's loop runs the first
    `_n_scipy_points`)."""
    if task == "phase_diagram":
        return 16 if quick else 64
    import jaxchute as jc

    return len(_mixed_points(jc, _n_scipy_points(task, quick), quick)[0])


def _n_scipy_points(task, quick):
    return 4 if quick else 8


# --- the tasks: (run, error) pairs; `run` returns numpy values ---------------------


def _task_fns(jc, task, quick):
    import jax

    P = jc.Params()
    if task == "solve":
        H, th = SOLVE_POINT

        def run(opts):
            sol = jc.solve(H, th, P, velocity=False, n_points=2, options=opts, throw=False)
            return np.asarray(sol.tH)

    elif task == "h_stop":

        def run(opts):
            return np.asarray(jc.h_stop(HSTOP_ANGLE, P, options=opts, throw=False))

    elif task == "h_stop_grad":

        def run(opts):
            g = jax.grad(lambda th, p: jc.h_stop(th, p, options=opts, throw=False), argnums=(0, 1))
            g_th, g_p = g(HSTOP_ANGLE, P)
            return np.array([float(g_th)] + [float(getattr(g_p, n)) for n in GRAD_NAMES[1:]])

    elif task == "hstop_curve":
        th = _curve_angles(16 if quick else 64)

        def run(opts):
            return np.asarray(jc.hstop_curve(th, P, options=opts, throw=False))

    elif task == "phase_diagram":
        H, th = _batch_points(16 if quick else 64)

        def run(opts):
            # the batched solve alone, as scipy's loop is: the second look (host-side, at
            # jammed points only, with thresholds at these options) is timed elsewhere
            pd = jc.phase_diagram(H, th, P, chunk_size=len(H), options=opts, second_look=False)
            return np.asarray(pd.tH)

    elif task == "phase_diagram_mixed":
        H, th, _ = _mixed_points(jc, _n_scipy_points(task, quick), quick)

        def run(opts):
            # default options but the solver: the second look is on
            pd = jc.phase_diagram(H, th, P, chunk_size=len(H), options=opts)
            return np.asarray(pd.tH)

    else:
        raise ValueError(f"unknown task {task!r}; expected one of {TASKS}")
    return run


def _error(task, value, ref):
    """Relative error: of the scalar, the worst over a curve / a batch, or of the gradient
    vector in the max norm. A lane whose flowing/jammed verdict differs from the reference
    counts as error 1."""
    value, ref = np.atleast_1d(value).astype(float), np.atleast_1d(ref).astype(float)
    if task == "h_stop_grad":
        return float(np.max(np.abs(value - ref)) / np.max(np.abs(ref)))
    both = np.isfinite(value) & np.isfinite(ref)
    if np.any(np.isfinite(value) != np.isfinite(ref)):
        return 1.0
    if not np.any(both):
        return float("nan")
    return float(np.max(np.abs(value[both] / ref[both] - 1.0)))


# --- scipy: the baseline a user would write ----------------------------------------------


def _scipy_fns(task, quick):
    import scipy_baseline as sb  # beside this file

    if task == "solve":
        H, th = SOLVE_POINT
        return lambda r: np.asarray(sb.stable_state(H, th, rtol=r)), 1
    if task == "h_stop":
        return lambda r: np.asarray(sb.h_stop(HSTOP_ANGLE, rtol=r)[1]), 1
    if task == "h_stop_grad":
        # central differences of the fold, each started from the fold itself (warm: the
        # cheapest finite-difference gradient a user could write)
        def grad(r):
            tH, H, _ = sb.h_stop(HSTOP_ANGLE, rtol=r)
            v0 = np.log([tH, H])
            out = []
            for name in GRAD_NAMES:
                base = HSTOP_ANGLE if name == "theta_deg" else sb.DEFAULT[name]
                h = 1e-4 * abs(base)
                vals = []
                for s in (1.0, -1.0):
                    par = dict(sb.DEFAULT)
                    th = HSTOP_ANGLE
                    if name == "theta_deg":
                        th = HSTOP_ANGLE + s * h
                    else:
                        par[name] = base + s * h
                    vals.append(sb.fold_newton(v0, th, par, rtol=r)[1])
                out.append((vals[0] - vals[1]) / (2 * h))
            return np.array(out)

        return grad, 1
    if task == "hstop_curve":
        th = _curve_angles(16 if quick else 64)
        return lambda r: np.asarray(sb.hstop_curve(th, rtol=r)[1]), len(th)
    if task in BATCH_TASKS:
        if task == "phase_diagram":
            H, th = _batch_points(16 if quick else 64)
        else:
            import jaxchute as jc

            H, th, _ = _mixed_points(jc, _n_scipy_points(task, quick), quick)
        n = _n_scipy_points(task, quick)  # scipy is timed on the first n points (sequential)
        return lambda r: np.array(
            [sb.stable_state(h, t, rtol=r) for h, t in zip(H[:n], th[:n])]
        ), n
    raise ValueError(task)


def _scipy_reference_check(task, ref, quick):
    """The jaxchute reference against an independent scipy computation (DOP853, rtol 1e-12;
    for the batch, its first points; for the gradient, central differences)."""
    f, n = _scipy_fns(task, quick)
    val = f(1e-12)
    if task in BATCH_TASKS:
        ref = np.atleast_1d(ref)[: len(val)]
    return _error(task, val, ref)


# --- work-precision ----------------------------------------------------------------------


def _configs(task, quick):
    """(solver, rtol) pairs of the work-precision diagram. Full: the explicit solvers at
    rtol 1e-4 to 1e-12 (three tolerances for the gradient and the curve), the implicit
    Kvaerno5 at 1e-4 to 1e-8 for solve and h_stop. --quick: Tsit5 only, at the
    default tolerance (1e-10) and, for `solve`, at 1e-6."""
    if task == "phase_diagram_mixed":  # each configuration compiles the second look too
        return [("Tsit5", 1e-10)] + (
            [] if quick else [("Dopri5", 1e-8), ("Dopri8", 1e-8), ("Dopri8", 1e-6)]
        )
    if not quick:
        explicit = ("Tsit5", "Dopri5", "Dopri8")
        if task in ("h_stop_grad", "hstop_curve"):  # the costliest to compile
            return [(s, r) for s in explicit for r in (1e-4, 1e-8, 1e-12)]
        out = [(s, r) for s in explicit for r in FULL_RTOLS]
        if task in ("solve", "h_stop"):  # the implicit solver costs 20-100x: loose tolerances
            out += [("Kvaerno5", r) for r in (1e-4, 1e-6, 1e-8)]
        return out
    if task == "solve":
        return [("Tsit5", 1e-6), ("Tsit5", 1e-10)]
    return [("Tsit5", 1e-10)]


def work_precision(jc, quick, tasks, rows_out):
    """Error against wall time for each task and (solver, rtol). The reference is jaxchute
    at REFERENCE (checked against scipy at rtol 1e-12); with --quick it is scipy at rtol
    1e-12 itself (one compilation fewer per task)."""
    n_rep = 2 if quick else 3
    summary = {}
    for task in tasks:
        run = _task_fns(jc, task, quick)
        t0 = time.perf_counter()
        if quick:  # the independent scipy computation is the reference
            ref = _scipy_fns(task, quick)[0](1e-12)
            check = float("nan")  # the reference is scipy itself
        else:
            ref = run(_options(jc, *REFERENCE))
            check = _scipy_reference_check(task, ref, quick)
        _progress(
            f"{task}: reference ({'scipy DOP853, rtol 1e-12' if quick else REFERENCE}) in "
            f"{time.perf_counter() - t0:.1f} s; reference vs scipy {check:.2e}"
        )
        summary[task] = {"reference_vs_scipy": check}
        for solver, rtol in _configs(task, quick):
            opts = _options(jc, solver, rtol)
            t0 = time.perf_counter()
            try:
                run(opts)  # compile
                compile_s = time.perf_counter() - t0
                t, val = _median_time(lambda: run(opts), 1 if solver == "Kvaerno5" else n_rep)
                err = _error(task, val[: np.size(ref)] if task in BATCH_TASKS else val, ref)
            except Exception as e:  # a solver that fails is reported, not fatal
                _progress(f"{task} {solver} {rtol:g}: failed ({type(e).__name__}: {e})")
                compile_s, t, err = float("nan"), float("nan"), float("nan")
            rows_out.append(
                dict(
                    task=task,
                    method="jaxchute",
                    solver=solver,
                    rtol=rtol,
                    time_s=t,
                    error=err,
                    first_call_s=compile_s,
                    # the whole batch ran (the quick reference covers only scipy's points)
                    points=_batch_size(task, quick) if task in BATCH_TASKS else 1,
                )
            )
            _progress(f"{task} {solver:8s} rtol {rtol:.0e}: {t * 1e3:9.2f} ms  error {err:.2e}")
        if task == "phase_diagram_mixed":
            summary[task]["per_kind"] = _mixed_per_kind(jc, quick, n_rep)
        # scipy baseline
        f, n_per = _scipy_fns(task, quick)
        scipy_rtols = (1e-8,) if quick else (1e-6, 1e-8, 1e-10, 1e-12)
        if task in ("hstop_curve", "h_stop_grad") and not quick:
            scipy_rtols = (1e-8, 1e-11)
        for r in scipy_rtols:
            t, val = _median_time(lambda: f(r), 1 if task in ("hstop_curve", "h_stop_grad") else 2)
            ref_cmp = np.atleast_1d(ref)[: len(np.atleast_1d(val))] if task in BATCH_TASKS else ref
            err = _error(task, val, ref_cmp)
            rows_out.append(
                dict(
                    task=task,
                    method="scipy",
                    solver="DOP853",
                    rtol=r,
                    time_s=t,
                    error=err,
                    first_call_s=float("nan"),
                    scipy_points=n_per,
                )
            )
            _progress(f"{task} scipy    rtol {r:.0e}: {t * 1e3:9.2f} ms  error {err:.2e}")
    return summary


def _per_unit(row, task, quick):
    """Time per unit of work: per point for the batch, per angle for the curve."""
    if task in BATCH_TASKS:
        n = row.get("scipy_points") or row.get("points") or (16 if quick else 64)
        return row["time_s"] / n
    if task == "hstop_curve":
        return row["time_s"] / (16 if quick else 64)
    return row["time_s"]


def ratios(rows, quick):
    """Per task: the cheapest jaxchute and scipy runs within the target error, their ratio."""
    out = {}
    for task in TASKS:
        target = TARGET_ERROR[task]

        def best(method):
            cand = [
                r
                for r in rows
                if r["task"] == task
                and r["method"] == method
                and np.isfinite(r["error"])
                and r["error"] <= target
            ]
            if not cand:
                return None
            return min(cand, key=lambda r: _per_unit(r, task, quick))

        j, s = best("jaxchute"), best("scipy")
        if j is None and s is None:
            continue
        entry = {"target_error": target}
        for name, r in (("jaxchute", j), ("scipy", s)):
            if r is not None:
                entry[name] = {
                    "solver": r["solver"],
                    "rtol": r["rtol"],
                    "error": r["error"],
                    "time_s": r["time_s"],
                    "per_unit_s": _per_unit(r, task, quick),
                }
        if j is not None and s is not None:
            entry["speedup"] = entry["scipy"]["per_unit_s"] / entry["jaxchute"]["per_unit_s"]
        out[task] = entry
    return out


# --- scaling (worker subprocesses) -------------------------------------------------------


def _run_worker(name, spec, env_extra=None, timeout=3000):
    env = dict(os.environ)
    env.update(env_extra or {})
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", name, json.dumps(spec)]
    # stderr (progress) goes straight through; the result is the last line of stdout
    res = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, env=env, timeout=timeout)
    if res.returncode != 0:
        raise RuntimeError(f"bench worker {name} {spec} failed (exit {res.returncode})")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _peak_rss_mb():
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1024.0 if sys.platform != "darwin" else r / 2**20


def _worker_setup(cache_dir=None):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxchute

    if cache_dir:  # compiled and traced programs, as the CLI keeps them
        jaxchute.enable_compilation_cache(cache_dir)
    return jax, jaxchute


def _worker_batch(spec):
    """Throughput of one batching mode against batch size."""
    jax, jc = _worker_setup(spec.get("cache_dir"))
    import jax.numpy as jnp

    from jaxchute._scan import classify, classify_chunk

    P, opts = jc.Params(), jc.Options()
    mode = spec["mode"]
    out = []
    for n in spec["sizes"]:
        H, th = _batch_points(n, seed=1)
        H, th = jnp.asarray(H), jnp.asarray(th)
        if mode == "vmap":
            real = jnp.ones(n, dtype=bool)
            f = lambda: classify_chunk(H, th, real, P, opts, 8, False, n)  # noqa: E731
        elif mode == "lax.map":
            g = jax.jit(
                lambda H, th: jax.lax.map(
                    lambda a: classify(a[0], a[1], P, opts, 8, False), (H, th)
                )
            )
            f = lambda: g(H, th)  # noqa: E731
        else:  # chunked (and, with two forced host devices, sharded)
            chunk = min(spec["chunk"], max(1, n // len(jax.local_devices())))
            f = lambda: jc.phase_diagram(H, th, P, chunk_size=chunk, second_look=False)  # noqa: E731
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        first = time.perf_counter() - t0
        n_rep = 1 if n >= 256 else 3
        t, _ = _median_time(lambda: jax.block_until_ready(f()), n_rep)
        out.append(
            dict(
                mode=mode,
                batch=n,
                time_s=t,
                points_per_s=n / t,
                first_call_s=first,
                peak_rss_mb=_peak_rss_mb(),
                devices=len(jax.local_devices()),
            )
        )
        _progress(f"batch {mode:8s} {n:5d}: {n / t:8.1f} points/s")
    return out


# entry points whose compile time is measured: (name, callable building the first call)
def _entry_point(jax, jc, name):
    P = jc.Params()
    if name == "flowing_states":
        return lambda: jc.flowing_states(40.0, 22.5, P).tH
    if name == "solve":
        return lambda: jc.solve(40.0, 22.5, P).t
    if name == "solve (H=400, multiple shooting)":
        return lambda: jc.solve(400.0, 22.5, P).t
    if name == "profiles":
        return lambda: jc.profiles(1.68, 40.0, 22.5, P).t
    if name == "phase_diagram":
        return lambda: jc.phase_diagram(np.array([10.0, 40.0]), np.array([22.0, 22.5]), P).tH
    if name == "h_stop":
        return lambda: jc.h_stop(22.0, P)
    if name == "grad h_stop":
        g = jax.grad(jc.h_stop, argnums=(0, 1))
        return lambda: g(22.0, P)
    if name == "hstop_curve":
        return lambda: jc.hstop_curve(np.linspace(21.0, 30.0, 8), P)
    if name == "theta_stop":
        return lambda: jc.theta_stop(40.0, P)
    if name == "theta_stop (H=200, multiple shooting)":
        return lambda: jc.theta_stop(200.0, P)
    if name == "sensitivity":
        return lambda: jc.sensitivity(np.linspace(21.0, 30.0, 4), P).H_stop
    raise ValueError(name)


ENTRY_POINTS = (
    "flowing_states",
    "solve",
    "solve (H=400, multiple shooting)",
    "profiles",
    "phase_diagram",
    "h_stop",
    "grad h_stop",
    "hstop_curve",
    "theta_stop",
    "theta_stop (H=200, multiple shooting)",
    "sensitivity",
)


def _worker_compile(spec):
    """First call (compile, or load from the persistent cache) and second call of one
    entry point in a fresh process."""
    jax, jc = _worker_setup(spec["cache_dir"])
    f = _entry_point(jax, jc, spec["entry"])
    t0 = time.perf_counter()
    jax.block_until_ready(f())
    first = time.perf_counter() - t0
    t, _ = _median_time(lambda: jax.block_until_ready(f()), 2)
    return dict(
        entry=spec["entry"],
        first_call_s=first,
        run_s=t,
        compile_s=first - t,
        peak_rss_mb=_peak_rss_mb(),
    )


def _worker_cost_vs_H(spec):
    jax, jc = _worker_setup(spec.get("cache_dir"))
    P = jc.Params()
    out = []
    for H in spec["H"]:
        f = lambda: jc.solve(H, 22.0, P, velocity=False, n_points=2).tH  # noqa: E731
        jax.block_until_ready(f())
        t, tH = _median_time(lambda: jax.block_until_ready(f()), 3)
        out.append(dict(H=H, time_s=t, tH=float(tH), multiple_shooting=H > jc.Options().H_switch))
        _progress(f"solve H = {H:6g}: {t * 1e3:8.1f} ms")
    return out


def _worker_wp(spec):
    """The work-precision rows of one task (a process per task: LLVM's code memory for
    some fifty compiled programs in one process ran out)."""
    jax, jc = _worker_setup(spec.get("cache_dir"))
    rows = []
    summary = work_precision(jc, spec["quick"], [spec["task"]], rows)
    return dict(rows=rows, summary=summary)


WORKERS = {
    "batch": _worker_batch,
    "compile": _worker_compile,
    "cost_vs_H": _worker_cost_vs_H,
    "wp": _worker_wp,
}


def scaling(quick):
    """Throughput against batch size per batching mode, solve's cost against H, and the
    compile time of each entry point, cold (empty persistent cache) and warm (from it)."""
    import jax

    cache = jax.config.jax_compilation_cache_dir  # the CLI's cache, shared with the workers
    sizes_all = (16,) if quick else (1, 16, 256, 4096)
    sizes_small = (16,) if quick else (1, 16, 256, 1024)
    two = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    modes = () if quick else (("vmap", sizes_small, None), ("lax.map", sizes_small, None))
    batch = []
    for mode, sizes, extra in modes + (("chunked", sizes_all, None), ("sharded", sizes_all, two)):
        _progress(f"scaling: {mode}")
        batch += _run_worker(
            "batch", {"mode": mode, "sizes": list(sizes), "chunk": 256, "cache_dir": cache}, extra
        )
    H_list = (10.0, 40.0) if quick else (10.0, 20.0, 40.0, 80.0, 100.0, 200.0, 400.0, 1000.0)
    _progress("scaling: cost against H")
    cost = _run_worker("cost_vs_H", {"H": list(H_list), "cache_dir": cache})
    entries = ("phase_diagram",) if quick else ENTRY_POINTS
    comp = []
    for entry in entries:
        with tempfile.TemporaryDirectory() as cache:
            cold = _run_worker("compile", {"entry": entry, "cache_dir": cache})
            warm = _run_worker("compile", {"entry": entry, "cache_dir": cache})
        comp.append(
            dict(
                entry=entry,
                cold_compile_s=cold["compile_s"],
                warm_compile_s=warm["compile_s"],
                run_s=cold["run_s"],
                peak_rss_mb=cold["peak_rss_mb"],
            )
        )
        _progress(
            f"compile {entry}: cold {cold['compile_s']:.1f} s, warm {warm['compile_s']:.2f} s"
        )
    return batch, cost, comp


# --- output ------------------------------------------------------------------------------


def _write_csv(path, rows):
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def _plots(out, rows, batch, cost, quick):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"Tsit5": "C3", "Dopri5": "C0", "Dopri8": "C1", "Kvaerno5": "C2", "DOP853": "C4"}
    tasks = [t for t in TASKS if any(r["task"] == t for r in rows)]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.8), squeeze=False)
    axes = axes[0]
    for ax, task in zip(axes, tasks):
        for solver in colours:
            sel = [
                r
                for r in rows
                if r["task"] == task and r["solver"] == solver and np.isfinite(r["time_s"])
            ]
            if not sel:
                continue
            sel = sorted(sel, key=lambda r: -r["rtol"])
            scipy = solver == "DOP853"
            t = [_per_unit(r, task, quick) for r in sel]
            e = [max(r["error"], 1e-16) for r in sel]
            ax.loglog(
                t,
                e,
                "s--" if scipy else "o-",
                color=colours[solver],
                label="scipy DOP853" if scipy else solver,
            )
        ax.axhline(TARGET_ERROR[task], color="grey", lw=0.8, ls=":")
        unit = (
            " per point" if task in BATCH_TASKS else " per angle" if task == "hstop_curve" else ""
        )
        ax.set_xlabel(f"wall time{unit} [s]")
        ax.set_title(task)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("relative error")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "work_precision.png"), dpi=120)
    plt.close(fig)

    if not (batch or cost):  # --no-scaling
        return
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    for mode in ("vmap", "lax.map", "chunked", "sharded"):
        sel = [b for b in batch if b["mode"] == mode]
        a1.loglog([b["batch"] for b in sel], [b["points_per_s"] for b in sel], "o-", label=mode)
    a1.set_xlabel("batch size")
    a1.set_ylabel("points / s")
    a1.set_title("phase-diagram throughput")
    a1.legend()
    a1.grid(True, which="both", alpha=0.3)
    a2.loglog([c["H"] for c in cost], [c["time_s"] for c in cost], "o-")
    a2.set_xlabel("H [grain diameters]")
    a2.set_ylabel("solve wall time [s]")
    a2.set_title("cost against H (22 deg)")
    a2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "scaling.png"), dpi=120)
    plt.close(fig)


def replot(out, quick=False):
    """Redraw the plots of an output directory from its CSV files."""

    def load(name, numeric):
        path = os.path.join(out, name)
        if not os.path.exists(path):
            return []
        with open(path) as fh:
            rows = list(csv.DictReader(fh))
        for r in rows:
            for k in numeric:
                if k in r and r[k] != "":
                    r[k] = float(r[k])
        return rows

    rows = load("work_precision.csv", ("rtol", "time_s", "error", "scipy_points"))
    for r in rows:
        if r.get("scipy_points") == "":
            r["scipy_points"] = None
    batch = load("scaling_batch.csv", ("batch", "points_per_s"))
    cost = load("cost_vs_H.csv", ("H", "time_s"))
    _plots(out, rows, batch, cost, quick)


def machine():
    import jax

    return dict(
        platform=platform.platform(),
        processor=platform.processor() or platform.machine(),
        cpu_count=os.cpu_count(),
        python=platform.python_version(),
        jax=jax.__version__,
        devices=[str(d) for d in jax.local_devices()],
    )


def run_bench(jc, out, quick=False, tasks=TASKS, do_scaling=True):
    os.makedirs(out, exist_ok=True)
    t_start = time.perf_counter()
    import jax

    rows, summary = [], {}
    for task in tasks:  # one process per task
        spec = {"task": task, "quick": quick, "cache_dir": jax.config.jax_compilation_cache_dir}
        try:
            res = _run_worker("wp", spec)
        except RuntimeError as e:  # reported, the other tasks still run
            _progress(str(e))
            continue
        rows += res["rows"]
        summary.update(res["summary"])
    _write_csv(os.path.join(out, "work_precision.csv"), rows)
    rat = ratios(rows, quick)
    batch, cost, comp = ([], [], [])
    if do_scaling:
        batch, cost, comp = scaling(quick)
        _write_csv(os.path.join(out, "scaling_batch.csv"), batch)
        _write_csv(os.path.join(out, "cost_vs_H.csv"), cost)
        _write_csv(os.path.join(out, "compile_times.csv"), comp)
    _plots(out, rows, batch, cost, quick)
    result = dict(
        mode="quick" if quick else "full",
        machine=machine(),
        reference=REFERENCE,
        reference_vs_scipy=summary,
        ratios=rat,
        wall_s=time.perf_counter() - t_start,
    )
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(result, fh, indent=2)
    print(
        f"jaxchute bench ({result['mode']}), {result['machine']['processor']}, "
        f"{result['machine']['cpu_count']} cores, jax {result['machine']['jax']}"
    )
    print(f"{'task':14s} {'target':>7s} {'jaxchute':>28s} {'scipy':>24s} {'speedup':>8s}")
    for task, e in rat.items():
        j, s = e.get("jaxchute"), e.get("scipy")
        js = f"{j['per_unit_s'] * 1e3:9.2f} ms ({j['solver']} {j['rtol']:.0e})" if j else "none"
        ss = f"{s['per_unit_s'] * 1e3:9.1f} ms (rtol {s['rtol']:.0e})" if s else "none"
        sp = f"{e['speedup']:7.1f}x" if "speedup" in e else "-"
        print(f"{task:14s} {e['target_error']:7.0e} {js:>28s} {ss:>24s} {sp:>8s}")
    print(
        f"wrote {out}/ (work_precision.csv/png, summary.json"
        + (
            ", scaling_batch.csv, cost_vs_H.csv, compile_times.csv, scaling.png)"
            if do_scaling
            else ")"
        )
        + f" in {result['wall_s']:.0f} s"
    )
    return result


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(
        prog="python benchmarks/bench.py",
        description="work-precision against scipy, scaling, compile times",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument("--quick", action="store_true", help="a reduced run (under five minutes)")
    ap.add_argument("--out", default="bench", help="output directory")
    ap.add_argument("--tasks", help=f"comma-separated subset of {','.join(TASKS)} (default: all)")
    ap.add_argument("--no-scaling", action="store_true", help="skip the scaling measurements")
    ap.add_argument("--worker", nargs=2, metavar=("NAME", "JSON"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:  # a measurement that needs a fresh process
        name, spec = args.worker
        print(json.dumps(WORKERS[name](json.loads(spec))))
        return 0
    tasks = tuple(t for t in args.tasks.split(",") if t) if args.tasks else TASKS
    for t in tasks:
        if t not in TASKS:
            ap.error(f"argument --tasks: unknown task {t!r}; expected some of {TASKS}")
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxchute

    jaxchute.enable_compilation_cache()
    run_bench(jaxchute, args.out, quick=args.quick, tasks=tasks, do_scaling=not args.no_scaling)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
