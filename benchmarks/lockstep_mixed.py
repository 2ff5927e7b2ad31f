"""A mixed batch (thin and thick layers) in lock-step lanes, after compilation: the
batched path that accelerators run (`phase_diagram(..., lanes=4)`), second look off.

    PYTHONPATH=/path/to/checkout python benchmarks/lockstep_mixed.py [OUT.json]

Eight points (H 20-400, theta 21-24 deg), chunks of four lanes; the median of three
batches after the first (which compiles), with the answers. Run it at two checkouts one
after the other to compare them. Not a test: nothing here asserts a time.
"""

import json
import sys
import tempfile
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
import jaxchute as jc  # noqa: E402

H = np.array([20.0, 300.0, 40.0, 150.0, 60.0, 400.0, 30.0, 100.0])
THETA = np.array([22.0, 22.0, 22.5, 21.5, 23.0, 21.0, 24.0, 22.2])


def main():
    jc.enable_compilation_cache(tempfile.mkdtemp())
    jc.phase_diagram(H, THETA, lanes=4, second_look=False)  # compiles
    times, pd = [], None
    for i in range(3):
        t = time.perf_counter()
        pd = jc.phase_diagram(H, THETA + 1e-6 * (i + 1), lanes=4, second_look=False)
        jax.block_until_ready(pd.tH)
        times.append(time.perf_counter() - t)
    out = {
        "seconds_per_batch": sorted(times)[1],
        "points": len(H),
        "tH": np.asarray(pd.tH).tolist(),
    }
    print(f"{out['seconds_per_batch']:.3f} s per batch of {len(H)} (median of 3)")
    if len(sys.argv) > 1:
        with open(sys.argv[1], "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
