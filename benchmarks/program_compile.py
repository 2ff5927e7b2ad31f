"""Tracing, lowering and XLA compilation of single programs, each jitted alone in this
process: what a change to the search costs (or saves) in compilation.

    PYTHONPATH=/path/to/checkout python benchmarks/program_compile.py [NAME,...] [--json OUT]

NAME is one of the programs below (default: theta_stop, the thin layer's bracketing
search: sweep, bisections, Newton and the probes of its fold; also h_stop's, a phase-diagram
chunk's, hstop_curve's, the thick chain's, h_stop's and the thick chain's derivatives at
their folds, one fit step and the fit's folds). Each is traced and lowered
once, then compiled with the options of jaxchute's stored programs. Besides the times it
prints the StableHLO's size, its while loops and how many inlined copies of each diffrax
solve the program holds once XLA inlines its calls (a function called from two places is
compiled twice): the count that the compilation follows.

Run it at two checkouts one after the other (twice, alternated: this machine's speed
varies by 1.5x within minutes) to compare them. Not a test.
"""

import argparse
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute import _fit, _programs, _scan, _states, _threshold  # noqa: E402

FITS = Path(__file__).resolve().parent.parent / "fits"
OPTIONS = jc.Options()
P = jc.Params()


def _programs_to_time():
    o = OPTIONS
    return {
        # the census of a thin layer: scan, brackets, Newton, spectra (flowing_states, and
        # the first of solve's programs)
        "census": (
            lambda H, t, p: _states._census(H, t, p, jnp.asarray(o.H_switch), o, 8, False),
            (jnp.asarray(40.0), jnp.asarray(22.5), P),
        ),
        # solve's derivatives at its known states (what `jax.grad` of solve compiles beside
        # the value's programs): a thin layer's, a thick one's (its nodes)
        "solve_tangent": lambda: _solve_tangent(40.0, 22.5, False),
        "solve_tangent_thick": lambda: _solve_tangent(300.0, 22.0, "multiple"),
        # h_stop's first program (single shooting's search in H)
        "h_stop": (
            lambda t, p: _threshold._h_stop(t, p, o, "single"),
            (jnp.array(22.0), P),
        ),
        # theta_stop of a thin layer (the search in theta)
        "theta_stop": (
            lambda H, p: _threshold._theta_stop(H, p, o, False),
            (jnp.array([20.0]), P),
        ),
        # a phase-diagram chunk of 4 thin points, lanes sequential (the CPU's default)
        "phase_chunk": (
            lambda h, t, r, p: _scan._chunk_of(h, t, r, p, o, 8, False, 1),
            (jnp.full(4, 20.0), jnp.full(4, 22.0), jnp.full(4, True), P),
        ),
        # the H_stop curve (continuation in theta, the search as its fallback)
        "hstop_curve": (
            lambda th, p: _threshold._hstop_curve(th, p, o),
            (jnp.array([22.0, 23.0]), P),
        ),
        # theta_stop of thick layers from a thin layer's fold (multiple shooting)
        "theta_stop_from_anchor": (
            lambda u, Ha, H, p: _threshold._theta_stop_from_anchor(u, Ha, H, p, o),
            (jnp.array([0.0, 0.36]), jnp.asarray(40.0), jnp.array([250.0, 500.0, 1000.0]), P),
        ),
        # the derivatives of h_stop at its known fold (what `jax.grad(jc.h_stop)` compiles
        # after the value's program): the implicit function theorem, no search
        "h_stop_tangent": _h_stop_tangent,
        # the same at a thick chain's known folds (`jax.grad` of theta_c or of a thick
        # theta_stop): the implicit function theorem on the extended multiple-shooting system
        "theta_stop_chain_tangent": _theta_stop_chain_tangent,
        # one fit step (Levenberg-Marquardt, residual "theta", b and z0 free) on the
        # shipped Pouliquen & Forterre 2002 set; the folds at its start are only shapes here
        "fit_step": _fit_step,
        # the fit's folds at every data point (fold_curve: continuation, bracketing fallback)
        "fit_folds": (
            lambda H, p, every: _fit._full_of(H, p, every, o, "theta"),
            (jnp.array([5.0, 10.0, 20.0]), P, jnp.asarray(False)),
        ),
    }


def _solve_tangent(H, theta, thick_path):
    args = (jnp.asarray(H), jnp.asarray(theta), P, jnp.asarray(OPTIONS.H_switch))
    static = (OPTIONS, 8, 201, True, thick_path)
    point = jax.eval_shape(lambda *a: _states._solve(*a, *static), *args)
    at = _programs._with_jacobian_at(_states._solve_at)
    return lambda xs, pt: at(xs, pt, *static), (args, point)


def _h_stop_tangent():
    o = OPTIONS
    out = jax.eval_shape(lambda t, p: _threshold._h_stop(t, p, o, "single"), jnp.array(22.0), P)
    at = _programs._with_jacobian_at(_threshold._h_stop_at)
    return lambda xs, out: at(xs, out, o, "single"), ((jnp.array(22.0), P), out)


def _theta_stop_chain_tangent():
    o = OPTIONS
    args = (jnp.array([0.0, 0.36]), jnp.asarray(40.0), jnp.array([250.0, 500.0, 1000.0]), P)
    chain = lambda u, Ha, H, p: _threshold._theta_stop_from_anchor(u, Ha, H, p, o)  # noqa: E731
    point = jax.eval_shape(chain, *args)  # (the Threshold, the folds' unknowns w)
    at = _programs._with_jacobian_at(_threshold._theta_stop_chain_at)
    return lambda xs, pt: at(xs, pt, o, True), ((args[2], P), point)


def _fit_step():
    data = jc.load_hstop_csv(FITS / "pouliquen_forterre_2002_glass.csv")
    optimizer = _fit._wrapped(None)
    base = _fit.prepare_params(P)
    problem, _ = _fit._problem_of(data, _fit.DEFAULT_FREE, "theta", {}, base, optimizer, OPTIONS)
    z = _fit.z_of(base, problem.free)
    us = jnp.zeros((len(data), 2))
    arrays = (
        z, optimizer.init(z), us, problem.fixed, problem.target, problem.scale,
        problem.weight, problem.base, problem.prior, problem.free_mask, 1.0 - problem.free_mask,
    )  # fmt: skip
    return lambda *a: _fit._step_of(*a, optimizer, OPTIONS, "theta"), arrays


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("names", nargs="?", default="theta_stop")
    ap.add_argument("--json", default=None, help="append the rows to this JSON file")
    args = ap.parse_args()
    table = _programs_to_time()
    rows = []
    for name in args.names.split(","):
        entry = table[name]  # (built here: the entries that trace to build are not timed)
        fn, fn_args = entry() if callable(entry) else entry
        jax.clear_caches()
        t0 = time.perf_counter()
        traced = jax.jit(fn).trace(*fn_args)
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        text = lowered.as_text()
        cpu = time.process_time()  # (CPU time: steadier than the wall clock on a busy machine)
        lowered.compile(_programs.compiler_options())
        t3, cpu = time.perf_counter(), time.process_time() - cpu
        solves = _programs.inlined_copies(text)
        row = dict(
            program=name,
            trace_s=round(t1 - t0, 2),
            lower_s=round(t2 - t1, 2),
            compile_s=round(t3 - t2, 2),
            compile_cpu_s=round(cpu, 2),
            stablehlo_chars=len(text),
            while_loops=text.count("stablehlo.while"),
            inlined_solves=sum(solves.values()),
        )
        rows.append(row)
        print(
            f"{name}: trace {row['trace_s']:.2f} s, lower {row['lower_s']:.2f} s, "
            f"compile {row['compile_s']:.2f} s ({row['compile_cpu_s']:.2f} s CPU); "
            f"StableHLO {len(text)} characters, "
            f"{row['while_loops']} while loops, {row['inlined_solves']} inlined diffrax "
            f"solves ({len(solves)} distinct)",
            flush=True,
        )
        jax.clear_caches()
    if args.json:
        try:
            with open(args.json) as f:
                old = json.load(f)
        except FileNotFoundError:
            old = []
        with open(args.json, "w") as f:
            json.dump(old + rows, f, indent=1)


if __name__ == "__main__":
    main()
