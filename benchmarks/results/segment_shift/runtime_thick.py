"""Run times after compilation, at one checkout (`PYTHONPATH=CHECKOUT python
runtime_probe.py CACHE_DIR`): medians of 5 calls each, printed as JSON (ms). The probe
behind docs/benchmarks.md's "A constant end for every solve". Not a test."""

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
    "h_stop(20.1) thick": lambda: jc.h_stop(20.1),
    "solve(300,22)": lambda: jc.solve(300.0, 22.0).tH,
    "theta_stop(300)": lambda: jc.theta_stop(300.0),
}
out = {}
for name, f in CALLS.items():
    jax.block_until_ready(f())
    times = []
    for _ in range(5):
        t = time.perf_counter()
        jax.block_until_ready(f())
        times.append(time.perf_counter() - t)
    out[name] = round(float(np.median(times)) * 1e3, 1)
print(json.dumps(out))
