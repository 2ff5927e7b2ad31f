"""One fit of a shipped dataset, timed as a user meets it: a fresh process with an empty
compilation cache (its first fit compiles; then a second fit in the same process), then a
new process with the cache that the first one filled. Each process's time runs from its
start (Python, `import jaxchute` and the data file included) to the fit's answer.

    python benchmarks/fit_time.py [--checkout PATH ...] [--dataset NAME] [--rounds N] [OUT.json]

Default: this checkout, forterre_pouliquen_2003_glass (18 points), `jc.fit`'s defaults, one
round. With several `--checkout`s the rounds alternate between them (side by side, each
with a cache of its own). Not a test: nothing here asserts a time.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

T_START = time.perf_counter()
ROOT = pathlib.Path(__file__).resolve().parents[1]


def child(cache, dataset, second):
    """In the timed process: fit (twice where `second`), print a JSON line."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxchute as jc

    jc.enable_compilation_cache(cache)
    data = jc.load_hstop_csv(ROOT / "fits" / f"{dataset}.csv")
    res = jc.fit(data)
    out = {"process_s": time.perf_counter() - T_START, "steps": res.n_steps}
    if second:
        t = time.perf_counter()
        res = jc.fit(data)
        out["second_fit_s"] = time.perf_counter() - t
    out.update(chi2=float(res.chi2), theta_c_deg=float(res.theta_c_deg), converged=res.converged)
    out["params"] = {n: float(getattr(res.params, n)) for n in ("a", "b", "beta", "z0")}
    print(json.dumps(out))


def _run(checkout, cache, dataset, second):
    env = dict(os.environ, PYTHONPATH=str(checkout))
    cmd = [sys.executable, __file__, "--child", cache, "--dataset", dataset]
    cmd += ["--second"] if second else []
    t = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    out = json.loads(p.stdout.strip().splitlines()[-1])
    out["wall_s"] = time.perf_counter() - t  # the interpreter's own start included
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", nargs="?", help="JSON file for the results")
    ap.add_argument("--checkout", action="append", help="a source tree (default: this one)")
    ap.add_argument("--dataset", default="forterre_pouliquen_2003_glass")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--second", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args.child, args.dataset, args.second)
    checkouts = [pathlib.Path(c).resolve() for c in (args.checkout or [ROOT])]
    rows = []
    for r in range(args.rounds):
        for c in checkouts:
            with tempfile.TemporaryDirectory() as cache:
                cold = _run(c, cache, args.dataset, second=True)
                warm = _run(c, cache, args.dataset, second=False)
            row = {"checkout": str(c), "round": r + 1, "dataset": args.dataset}
            row.update(cold_process_s=cold["wall_s"], second_fit_s=cold["second_fit_s"])
            row.update(warm_process_s=warm["wall_s"], steps=cold["steps"], chi2=cold["chi2"])
            row.update(theta_c_deg=cold["theta_c_deg"], params=cold["params"])
            row["same_answer_warm"] = warm["chi2"] == cold["chi2"]
            rows.append(row)
            print(
                f"{c.name}: empty cache {row['cold_process_s']:.1f} s (second fit "
                f"{row['second_fit_s']:.1f} s), warm cache {row['warm_process_s']:.1f} s, "
                f"{row['steps']} steps, chi2 {row['chi2']:.12g}",
                flush=True,
            )
    if args.out:
        pathlib.Path(args.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
