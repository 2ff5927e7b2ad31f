"""Run times after compilation, at one checkout (`PYTHONPATH=CHECKOUT python
runtime_probe.py CACHE_DIR [NAME;...]`): medians of 5 calls each, printed as JSON (ms). The
probe behind docs/benchmarks.md's "A constant end for every solve" (the default calls) and
"Segments shifted, not scaled" (`"h_stop(20.1) thick;solve(300,22);theta_stop(300)"`).
Not a test."""

import json
import sys
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
import jaxchute as jc  # noqa: E402

jc.enable_compilation_cache(sys.argv[1])
rng = np.random.default_rng(0)
H, th = rng.uniform(20, 80, 32), rng.uniform(21, 26, 32)
CALLS = {
    "solve(40,22.5)": lambda: jc.solve(40.0, 22.5).tH,
    "solve(300,22)": lambda: jc.solve(300.0, 22.0).tH,
    "h_stop(22)": lambda: jc.h_stop(22.0),
    "h_stop(20.1) thick": lambda: jc.h_stop(20.1),  # (not in the default run)
    "theta_stop(300)": lambda: jc.theta_stop(300.0),
    # a 32 x 32 grid (the H column against every angle)
    "phase_diagram 32 pts": lambda: jc.phase_diagram(H[:, None], th).flowing,
}
DEFAULT = [n for n in CALLS if n != "h_stop(20.1) thick"]
out = {}
for name in sys.argv[2].split(";") if len(sys.argv) > 2 else DEFAULT:
    f = CALLS[name]
    jax.block_until_ready(f())
    times = []
    for _ in range(5):
        t = time.perf_counter()
        jax.block_until_ready(f())
        times.append(time.perf_counter() - t)
    out[name] = round(float(np.median(times)) * 1e3, 1)
print(json.dumps(out))
