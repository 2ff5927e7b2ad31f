"""XLA compile options tried on one stored program: compilation time against run time.

    python benchmarks/xla_options.py [PROGRAM] ['{"xla_option": value}' ...]

PROGRAM is `h_stop` (default) or `theta_stop`, the thin layer's searches. The program is
traced and lowered once; then, for each JSON dict of options (merged into jaxchute's own,
`_programs.compiler_options`), a fresh compilation is timed and the compiled program run
five times (the fastest printed, with its answer). Without arguments it tries the options
of 2026-12-24 (XLA of jaxlib 0.10.2): LLVM's optimisation levels 0 and 1, LLVM's cheaper
passes, and with the two HLO passes that XLA's compile profile shows as the largest
(`TF_CPP_VMODULE=cpu_compiler=2,hlo_pass_pipeline=1` logs every pass's time) switched off.
Run the whole script twice to see this machine's drift. Not a test.
"""

import json
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute import _programs, _threshold  # noqa: E402

TRIED = [
    {},
    {"xla_backend_optimization_level": 0},
    {"xla_backend_optimization_level": 1},
    {"xla_llvm_disable_expensive_passes": True},
    {"xla_disable_hlo_passes": "while-loop-invariant-code-motion"},
    {"xla_disable_hlo_passes": "while-loop-invariant-code-motion,simplify-while-loops"},
]


def _program(name):
    o, p = jc.Options(), jc.Params()
    if name == "h_stop":
        return (lambda t, p_: _threshold._h_stop(t, p_, o, "single")), (jnp.array(22.0), p)
    return (lambda H, p_: _threshold._theta_stop(H, p_, o, False)), (jnp.array([20.0]), p)


def main():
    name = sys.argv[1] if len(sys.argv) > 1 else "h_stop"
    tried = [json.loads(a) for a in sys.argv[2:]] or TRIED
    fn, args = _program(name)
    lowered = jax.jit(fn).trace(*args).lower()
    for extra in tried:
        options = dict(_programs.compiler_options(), **extra)
        t0 = time.perf_counter()
        compiled = lowered.compile(options)
        compile_s = time.perf_counter() - t0
        out = jax.block_until_ready(compiled(*args))
        runs = []
        for _ in range(5):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*args))
            runs.append(time.perf_counter() - t0)
        answer = jax.tree_util.tree_leaves(out)[0]
        print(
            f"{name} {extra}: compile {compile_s:.2f} s, run {min(runs) * 1e3:.1f} ms, "
            f"answer {float(answer):.12g}",
            flush=True,
        )


if __name__ == "__main__":
    main()
