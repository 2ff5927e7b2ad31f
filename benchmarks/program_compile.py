"""Tracing, lowering and XLA compilation of one program, theta_stop's for a thin layer
(the bracketing search: sweep, bisections, Newton and the probes of its fold), jitted
alone in this process: what a change to the search costs in compilation.

    PYTHONPATH=/path/to/checkout python benchmarks/program_compile.py

Run it at two checkouts one after the other to compare them. Not a test.
"""

import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute import _threshold  # noqa: E402


def main():
    options = jc.Options()
    f = jax.jit(lambda H, p: _threshold._theta_stop(H, p, options, False))
    t0 = time.perf_counter()
    traced = f.trace(jnp.array([20.0]), jc.Params())
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    text = lowered.as_text()
    lowered.compile()
    t3 = time.perf_counter()
    print(f"trace {t1 - t0:.2f} s, lower {t2 - t1:.2f} s, compile {t3 - t2:.2f} s")
    print(f"StableHLO: {len(text)} characters, {text.count('stablehlo.while')} while loops")


if __name__ == "__main__":
    main()
