"""vmap against lax.map (and chunked vmap) for the phase-diagram classification.

A vmapped while-loop runs until its slowest lane finishes; lax.map runs lanes one after
another. This measures both on the same batch, side by side, and writes a JSON file.

    python benchmarks/batching.py [--n 32] [--out benchmarks/results/batching.json]
"""

import argparse
import json
import os
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute._scan import _classify  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/batching.json")
    args = ap.parse_args()
    params, options = jc.Params(), jc.Options()
    key = jax.random.PRNGKey(0)
    k1, k2 = jax.random.split(key)
    H = jax.random.uniform(k1, (args.n,), minval=2.0, maxval=60.0)
    th = jax.random.uniform(k2, (args.n,), minval=20.0, maxval=30.0)
    f = lambda h, t: _classify(h, t, params, options, 8)  # noqa: E731
    runs = {
        "vmap": eqx.filter_jit(lambda H, th: jax.vmap(f)(H, th)),
        "lax.map": eqx.filter_jit(lambda H, th: jax.lax.map(lambda a: f(*a), (H, th))),
        "chunked vmap (8)": eqx.filter_jit(
            lambda H, th: jax.lax.map(lambda a: f(*a), (H, th), batch_size=8)
        ),
    }
    res = {
        "n": args.n,
        "machine": platform.processor() or platform.machine(),
        "devices": [str(d) for d in jax.devices()],
        "jax": jax.__version__,
    }
    ref = None
    for name, fn in runs.items():
        t0 = time.perf_counter()
        out = fn(H, th)
        jax.block_until_ready(out.flowing)
        compile_s = time.perf_counter() - t0
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(H + 0.0, th).flowing)
            times.append(time.perf_counter() - t0)
        t = sorted(times)[len(times) // 2]
        if ref is None:
            ref = out
        agree = bool(jnp.all(out.flowing == ref.flowing))
        res[name] = {
            "median_s": t,
            "per_point_ms": 1e3 * t / args.n,
            "first_call_s": compile_s,
            "agrees_with_vmap": agree,
        }
        print(f"{name:18s} {1e3 * t / args.n:8.2f} ms/point  (first call {compile_s:.1f} s)")
    res["ratio_lax_map_over_vmap"] = res["lax.map"]["median_s"] / res["vmap"]["median_s"]
    print(f"lax.map / vmap time ratio: {res['ratio_lax_map_over_vmap']:.2f}")
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
