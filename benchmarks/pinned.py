"""One process on all cores against the same process pinned to one core, side by side.

    python benchmarks/pinned.py [--out benchmarks/results/pinned] [--rounds 2]

XLA's CPU runtime hands the small steps of this solver's loops between its threads. This
times a few concrete calls after compilation (median of 7, warm persistent cache filled by
a first process) in fresh processes, alternately with every core and under `taskset -c 0`
(Linux), and prints the ratios. Not a test: nothing here asserts a time.
"""

import argparse
import json
import pathlib
import shutil
import subprocess
import sys
import tempfile

ROWS = """
import json, sys, time, jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import jaxchute as jc
jc.enable_compilation_cache(sys.argv[1])
rng = np.random.default_rng(0)
H, th = rng.uniform(20, 80, 64), rng.uniform(21, 26, 64)
rows = {
    "flowing_states(40, 22.5)": lambda i: jc.flowing_states(40.0, 22.5 + 1e-6 * i).tH,
    "h_stop(22)": lambda i: jc.h_stop(22.0 + 1e-6 * i),
    "theta_stop(20)": lambda i: jc.theta_stop(20.0 + 1e-6 * i),
    "phase_diagram, 64 points (per point)": lambda i: jc.phase_diagram(H, th + 1e-6 * i).tH,
}
out = {}
for name, f in rows.items():
    jax.block_until_ready(f(0))
    ts = []
    for i in range(1, 8):
        t = time.perf_counter()
        jax.block_until_ready(f(i))
        ts.append(time.perf_counter() - t)
    out[name] = float(np.median(ts)) * 1e3 / (64 if "per point" in name else 1)
print(json.dumps(out))
"""


def _run(cache, pinned):
    cmd = (["taskset", "-c", "0"] if pinned else []) + [sys.executable, "-c", ROWS, cache]
    res = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/results/pinned")
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    if shutil.which("taskset") is None:
        sys.exit("pinned.py: needs `taskset` (Linux util-linux)")
    cache = tempfile.mkdtemp(prefix="jaxchute-pinned-")
    _run(cache, False)  # compiles and fills the cache
    runs = {"all cores": [], "one core": []}
    for _ in range(args.rounds):
        runs["all cores"].append(_run(cache, False))
        runs["one core"].append(_run(cache, True))
    shutil.rmtree(cache, ignore_errors=True)
    print(f"{'call (ms, median of 7 per run)':40s} {'all cores':>18s} {'one core':>18s}  ratio")
    for name in runs["all cores"][0]:
        a = [r[name] for r in runs["all cores"]]
        b = [r[name] for r in runs["one core"]]
        fa = "/".join(f"{x:.1f}" for x in a)
        fb = "/".join(f"{x:.1f}" for x in b)
        print(f"{name:40s} {fa:>18s} {fb:>18s}  {min(a) / min(b):.2f}")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "pinned.json").write_text(json.dumps(runs, indent=1))


if __name__ == "__main__":
    main()
