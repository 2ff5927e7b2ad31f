"""Timings after compilation quoted in the README (medians of 3):

python benchmarks/timings.py
"""

import time

import jax

jax.config.update("jax_enable_x64", True)  # before jaxchute creates any array

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxchute as jc  # noqa: E402


def median_time(f, n=3):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main():
    P = jc.Params()
    jc.h_stop(22.0, P)  # compile
    print("h_stop point", median_time(lambda: jc.h_stop(22.3, P)), flush=True)
    g = jax.grad(jc.h_stop, argnums=(0, 1))
    g(22.0, P)
    print("h_stop gradient (theta + params)", median_time(lambda: g(22.3, P)), flush=True)
    th = jnp.linspace(20.6, 30.0, 64)
    jc.hstop_curve(th, P, throw=False)
    t = median_time(lambda: jc.hstop_curve(th + 0.01, P, throw=False), n=2)
    print("64-angle curve", t, flush=True)
    jc.solve(40.0, 22.5, P)
    print("solve H=40", median_time(lambda: jc.solve(40.0, 22.6, P)), flush=True)
    jc.solve(1000.0, 22.0, P)
    print("solve H=1000", median_time(lambda: jc.solve(1000.0, 22.1, P)), flush=True)


if __name__ == "__main__":
    main()
