"""Two programs (h_stop's and theta_stop's, the thin layers' searches), traced and
lowered first, then compiled one after the other and side by side in two threads: what
`_programs`' thread pool can give on this machine. Each compilation is a fresh one (caches
cleared between the two ways, which alternate).

    python benchmarks/compile_side_by_side.py [ROUNDS]

Not a test: it prints wall times.
"""

import sys
import time
from concurrent.futures import ThreadPoolExecutor

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute import _programs, _threshold  # noqa: E402


def _lowered():
    o, p = jc.Options(), jc.Params()
    h_stop = jax.jit(lambda t, p_: _threshold._h_stop(t, p_, o, "single"))
    theta_stop = jax.jit(lambda H, p_: _threshold._theta_stop(H, p_, o, False))
    return [
        h_stop.trace(jnp.array(22.0), p).lower(),
        theta_stop.trace(jnp.array([20.0]), p).lower(),
    ]


def _compile(lowered, side_by_side):
    options = _programs.compiler_options()
    t0 = time.perf_counter()
    if side_by_side:
        with ThreadPoolExecutor(len(lowered)) as pool:
            list(pool.map(lambda low: low.compile(options), lowered))
    else:
        for low in lowered:
            low.compile(options)
    return time.perf_counter() - t0


def main():
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 2
    for r in range(rounds):
        for side_by_side in (False, True) if r % 2 == 0 else (True, False):
            jax.clear_caches()
            lowered = _lowered()
            way = "side by side" if side_by_side else "one after the other"
            print(f"{way}: {_compile(lowered, side_by_side):.2f} s", flush=True)


if __name__ == "__main__":
    main()
