"""Phase-diagram throughput against batch size on the default JAX device (for a GPU check).

    python benchmarks/gpu_throughput.py OUT.json [--max-batch 4096]

Prepared for a machine with a GPU (jax[cuda] installed); runs in a few minutes. Each batch
is one chunk (`chunk_size` = batch), so on an accelerator it is one vmapped program; the
first call of each size (compilation) is reported apart from the median of two timed calls.
The batched program alone is timed (`second_look=False`: the second look at jammed points
runs in Python, point by point). Its stability test is made of matrix products
(`_spectral_abscissa`), so nothing in it runs on the host.
"""

import argparse
import json
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from bench import _batch_points, machine  # noqa: E402  (beside this file)

import jaxchute as jc  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--max-batch", type=int, default=4096)
    args = ap.parse_args()
    rows = []
    n = 1
    while n <= args.max_batch:
        H, th = _batch_points(n, seed=1)
        t0 = time.perf_counter()
        pd = jc.phase_diagram(H, th, chunk_size=n, second_look=False)
        jax.block_until_ready(pd.tH)
        first = time.perf_counter() - t0
        ts = []
        for _ in range(2):
            t0 = time.perf_counter()
            jax.block_until_ready(jc.phase_diagram(H, th, chunk_size=n, second_look=False).tH)
            ts.append(time.perf_counter() - t0)
        t = float(np.median(ts))
        rows.append(
            dict(
                batch=n,
                time_s=t,
                points_per_s=n / t,
                first_call_s=first,
                flowing=int(np.sum(np.asarray(pd.flowing))),
            )
        )
        print(f"batch {n:5d}: {n / t:9.1f} points/s (first call {first:.1f} s)", flush=True)
        n *= 4
    with open(args.out, "w") as fh:
        json.dump(dict(machine=machine(), rows=rows), fh, indent=2)


if __name__ == "__main__":
    main()
