"""Single-point run times after compilation: a few concrete calls, median of 5.

    PYTHONPATH=/path/to/checkout python benchmarks/single_point.py [OUT.json]

Run it at two checkouts one after the other (a `git worktree` each) to compare them side
by side on one machine; each process uses a fresh compilation cache, and the first call of
each row (which compiles) is not timed. Not a test: nothing here asserts a time.
"""

import json
import sys
import tempfile
import time

import jax

jax.config.update("jax_enable_x64", True)
import jaxchute as jc  # noqa: E402

ROWS = {
    "flowing_states(40, 22.5)": lambda i: jc.flowing_states(40.0, 22.5 + 1e-6 * i).tH,
    "solve(40, 22.5)": lambda i: jc.solve(40.0, 22.5 + 1e-6 * i).tH,
    "flowing_states(100, 22.5)": lambda i: jc.flowing_states(100.0, 22.5 + 1e-6 * i).tH,
    "h_stop(19.0), below theta_inf": lambda i: jc.h_stop(19.0 + 1e-6 * i),
    "h_stop(22.0), H_stop 10.6": lambda i: jc.h_stop(22.0 + 1e-6 * i),
    "h_stop(21.0), H_stop 19.1": lambda i: jc.h_stop(21.0 + 1e-6 * i),
    # multiple shooting: a thick state, a thick layer's threshold, the thick-layer limit
    "solve(400, 22.0)": lambda i: jc.solve(400.0, 22.0 + 1e-6 * i).tH,
    "h_stop(20.1), H_stop 60": lambda i: jc.h_stop(20.1 + 1e-6 * i),
    "theta_c()": lambda i: jc.theta_c(jc.Params(b=0.111 + 1e-9 * i)).theta_c_deg,
}


def main():
    jc.enable_compilation_cache(tempfile.mkdtemp())
    out = {}
    for name, f in ROWS.items():
        jax.block_until_ready(f(0))
        times = []
        for i in range(1, 6):
            t = time.perf_counter()
            jax.block_until_ready(f(i))
            times.append(time.perf_counter() - t)
        out[name] = sorted(times)[2]
        print(f"{name:32s} {1e3 * out[name]:8.1f} ms (median of 5)")
    if len(sys.argv) > 1:
        with open(sys.argv[1], "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
