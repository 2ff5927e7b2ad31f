"""Latency of every public entry point: a fresh process to its first answer, cold and warm.

    python benchmarks/latency.py [--out benchmarks/results/latency] [--only NAME,...]

With `--only`, the named rows of an existing `latency.json` in `--out` are replaced and
the others kept.

For each entry point two fresh Python processes run, one after the other, with one new,
empty compilation cache (`jaxchute.enable_compilation_cache`): the first compiles (cold),
the second finds everything in the cache (warm). Each process reports the time to import
jaxchute, the time from the call to its answer (tracing, lowering, compilation or cache
loading, and the computation itself), the number of XLA compilations (JAX's monitoring
events: compilation requests `/jax/core/compile/backend_compile_duration` less persistent
cache hits `/jax/compilation_cache/cache_hits`) and the time they took. A third process with
the store of traced programs switched off (`JAXCHUTE_NO_PROGRAMS=1`) traces the entry point
as a user's own `jit` would; the program it lowers is not the stored one, so it also
compiles: that column is the cold time without the store. The program size is that of the
serialised StableHLO the cold process stored (`cache/programs/*.jaxexport`).

Writes `latency.json` and `latency.md` (a table) to `--out`.

To time another checkout, run from outside any checkout with `PYTHONPATH=/path/to/it`:
the worker processes (`python -c`) import jaxchute from the current directory first.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import textwrap

ENTRY_POINTS = {
    "solve": "jc.solve(40.0, 22.5).tH",
    # a jammed point above theta_inf: the census, then the jammed verdict's own check
    "solve jammed": "bool(jc.solve(5.0, 21.0, throw=False).flowing)",
    "flowing_states": "jc.flowing_states(40.0, 22.5).tH",
    "h_stop": "jc.h_stop(22.0)",
    # a thick layer (H_stop 60 > fold_H_switch): single shooting's program, then the fold
    # curve's
    "h_stop thick": "jc.h_stop(20.1)",
    "sensitivity": "jc.sensitivity([22.0]).derivative['a']",
    "grad h_stop": "jax.grad(jc.h_stop)(22.0)",
    # a value, then a gradient in one process: the gradient adds only the derivatives at
    # the fold (`h_stop-tangent`) to the value's program
    "h_stop then grad": "(jc.h_stop(21.0), jax.grad(jc.h_stop)(22.0))[1]",
    "theta_stop": "jc.theta_stop(20.0)",
    # a thick layer at the parameters of the four-parameter forterre fit (fits/README), where
    # single shooting's fold at H = 40 fails and the chain starts from H = 10
    "theta_stop thick (fitted)": (
        "jc.theta_stop(80.0, jc.Params(a=4.704, b=0.5872, beta=2.488, alpha0=0.05, z0=0.1068))"
    ),
    "theta_c": "jc.theta_c().theta_c_deg",
    # derivatives of thick thresholds: the tangent rule at the multiple-shooting fold
    "grad h_stop thick": "jax.grad(jc.h_stop)(20.1)",
    "grad theta_stop thick": "jax.grad(jc.theta_stop, argnums=1)(300.0, jc.Params()).a",
    "grad theta_c": "jax.grad(lambda p: jc.theta_c(p).theta_c_deg)(jc.Params()).a",
    # a thick value, then a gradient: the gradient adds the chain's tangent program alone
    "theta_stop thick then grad": (
        "(jc.theta_stop(100.0), jax.grad(jc.theta_stop, argnums=1)(300.0, jc.Params()).a)[1]"
    ),
    # profile sensitivities: reverse mode through `solve` (a thin layer, a thick one)
    "grad solve": "jax.grad(lambda a: jc.solve(40.0, 22.5, jc.Params(a=a)).v[-1])(1.3)",
    "grad solve thick": "jax.grad(lambda a: jc.solve(300.0, 22.0, jc.Params(a=a)).tH)(1.3)",
    # every root's derivative (the largest: the stable state's)
    "grad flowing_states": (
        "jax.grad(lambda a: jax.numpy.nanmax("
        "jc.flowing_states(40.0, 22.5, jc.Params(a=a)).tH))(1.3)"
    ),
    "hstop_curve": "jc.hstop_curve([22.0, 23.0, 25.0])",
    "phase_diagram": "jc.phase_diagram([20.0, 30.0, 60.0], [22.0, 23.0, 21.0]).flowing",
    # the walk to H = 40 (theta_stop's program starts it), then to 1000 (theta_c's program)
    "threshold_curve": "jc.threshold_curve(H=(2.0, 40.0)).H",
    "threshold_curve to 1000": "jc.threshold_curve().H",
    "fit (1 step)": ("jc.fit(jc.load_hstop_csv(DATA), free=('a', 'b'), max_steps=1).params.a"),
}

WORKER = textwrap.dedent(
    """
    import json, os, sys, time
    t0 = time.perf_counter()
    import jax
    jax.config.update("jax_enable_x64", True)
    import jaxchute as jc
    t_import = time.perf_counter() - t0
    jc.enable_compilation_cache(sys.argv[1])
    if os.environ.get("JAXCHUTE_NO_PROGRAMS"):
        from jaxchute import _programs
        _programs.set_program_dir(None)
    DATA = sys.argv[3]
    compiles, hits = [], []
    def listener(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(duration)
    def on_hit(event, **kw):
        if event == "/jax/compilation_cache/cache_hits":
            hits.append(1)
    jax.monitoring.register_event_duration_secs_listener(listener)
    jax.monitoring.register_event_listener(on_hit)
    t1 = time.perf_counter()
    value = jax.block_until_ready(eval(sys.argv[2]))
    t_answer = time.perf_counter() - t1
    print(json.dumps({"import_s": t_import, "answer_s": t_answer,
                      "n_compiles": len(compiles) - len(hits),
                      "n_cache_hits": len(hits), "compile_s": sum(compiles)}))
    """
)


def _run(code, cache, data, env_extra=None):
    env = dict(os.environ, **(env_extra or {}))
    proc = subprocess.run(
        [sys.executable, "-c", WORKER, cache, code, data],
        capture_output=True,
        text=True,
        env=env,
    )
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks/results/latency")
    ap.add_argument("--only", default="", help="comma-separated entry point names")
    args = ap.parse_args(argv)
    root = pathlib.Path(__file__).resolve().parents[1]
    data = str(root / "fits" / "forterre_pouliquen_2003_glass.csv")
    names = [n for n in ENTRY_POINTS if not args.only or n in args.only.split(",")]
    rows = {}
    for name in names:
        code = ENTRY_POINTS[name]
        with tempfile.TemporaryDirectory(prefix="jaxchute-latency-") as cache:
            cold = _run(code, cache, data)
            stored = list(pathlib.Path(cache, "programs").glob("*.jaxexport"))
            cold["program_kB"] = sum(f.stat().st_size for f in stored) / 1e3
            warm = _run(code, cache, data)
            untraced = _run(code, cache, data, {"JAXCHUTE_NO_PROGRAMS": "1"})
        rows[name] = {"cold": cold, "warm": warm, "warm_traced": untraced}
        sys.stderr.write(
            f"{name:16s} cold {cold['answer_s']:6.2f} s ({cold['n_compiles']} compiles)  "
            f"warm {warm['answer_s']:5.2f} s ({warm['n_compiles']} compiles)  "
            f"no store {untraced['answer_s']:5.2f} s  import {warm['import_s']:.2f} s\n"
        )
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.only and (out / "latency.json").exists():
        kept = json.loads((out / "latency.json").read_text())
        rows = {n: rows.get(n, kept.get(n)) for n in ENTRY_POINTS if n in rows or n in kept}
    (out / "latency.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "| entry point | cold: first answer (compiles) | warm: first answer (compiles) "
        "| cold, without the program store | import | program |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        c, w, t = r["cold"], r["warm"], r["warm_traced"]
        lines.append(
            f"| `{name}` | {c['answer_s']:.2f} s ({c['n_compiles']}) | "
            f"{w['answer_s']:.2f} s ({w['n_compiles']}) | {t['answer_s']:.2f} s | "
            f"{w['import_s']:.2f} s | {c['program_kB']:.0f} kB |"
        )
    (out / "latency.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
