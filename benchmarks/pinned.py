"""XLA's CPU runtime threads, side by side: XLA's default intra-op pool, the one intra-op
thread that importing jaxchute starts it with (`jaxchute._runtime`), and the whole process
pinned to one core.

    python benchmarks/pinned.py [--out benchmarks/results/pinned] [--rounds 2]

XLA's CPU runtime hands the small steps of this solver's loops between its threads. This
times a few concrete calls after compilation (median of 7, warm persistent cache filled by
a first process) in fresh processes, in turn with `JAXCHUTE_ONE_RUNTIME_THREAD=0` (XLA's
pool, every core), by default (one intra-op thread, every core for the rest) and under
`taskset -c 0` (Linux), prints the ratios to the first and whether every answer is the
same to the last bit. Not a test: nothing here asserts a time.
"""

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile

import numpy as np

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
    "solve(400, 22)": lambda i: jc.solve(400.0, 22.0 + 1e-6 * i).tH,
    "theta_c()": lambda i: jc.theta_c(jc.Params(b=0.111 + 1e-9 * i)).theta_c_deg,
}
out, answers = {}, {}
for name, f in rows.items():
    answers[name] = np.asarray(f(0)).ravel().tolist()
    ts = []
    for i in range(1, 8):
        t = time.perf_counter()
        jax.block_until_ready(f(i))
        ts.append(time.perf_counter() - t)
    out[name] = float(np.median(ts)) * 1e3 / (64 if "per point" in name else 1)
print(json.dumps({"ms": out, "answers": answers}))
"""


MODES = {  # name: (taskset prefix, environment)
    "XLA's pool": ([], {"JAXCHUTE_ONE_RUNTIME_THREAD": "0"}),
    "one thread": ([], {}),
    "one core": (["taskset", "-c", "0"], {}),
}


def _run(cache, mode):
    prefix, env = MODES[mode]
    cmd = prefix + [sys.executable, "-c", ROWS, cache]
    env = {**os.environ, **env}
    res = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, check=True, env=env)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="benchmarks/results/pinned")
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    if shutil.which("taskset") is None:
        sys.exit("pinned.py: needs `taskset` (Linux util-linux)")
    cache = tempfile.mkdtemp(prefix="jaxchute-pinned-")
    _run(cache, "one thread")  # compiles and fills the cache
    runs = {mode: [] for mode in MODES}
    answers = []
    for _ in range(args.rounds):
        for mode in MODES:
            res = _run(cache, mode)
            runs[mode].append(res["ms"])
            answers.append(res["answers"])
    shutil.rmtree(cache, ignore_errors=True)
    print(f"{'call (ms, median of 7 per run)':38s}" + "".join(f"{m:>20s}" for m in MODES))
    first = next(iter(MODES))
    for name in runs[first][0]:
        best_first = min(r[name] for r in runs[first])
        cells = []
        for mode in MODES:
            t = [r[name] for r in runs[mode]]
            ratio = "" if mode == first else f" ({best_first / min(t):.2f})"  # best to best
            cells.append("/".join(f"{x:.0f}" for x in t) + ratio)
        print(f"{name:38s}" + "".join(f"{c:>20s}" for c in cells))
    same = len({json.dumps(a) for a in answers}) == 1  # (NaN != NaN: compare the text)
    print(f"answers identical to the last bit in every mode and run: {same}")
    for name in answers[0]:
        v = np.array([a[name] for a in answers])  # runs x values
        rel = np.nanmax(np.abs(v - v[0]) / np.maximum(np.abs(v[0]), 1e-300), initial=0.0)
        print(f"  {name:38s} largest relative difference between runs {rel:.1e}")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "pinned.json").write_text(json.dumps(dict(ms=runs, same_answers=same), indent=1))


if __name__ == "__main__":
    main()
