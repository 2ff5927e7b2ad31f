"""Single-point run times after compilation: a few concrete calls, median of 5.

    PYTHONPATH=/path/to/checkout python benchmarks/single_point.py [OUT.json [WORD]]

(WORD: only the rows whose name contains it; several, comma-separated: any of them.)

Run it at two checkouts one after the other (a `git worktree` each) to compare them side
by side on one machine; each process uses a fresh compilation cache, and the first call of
each row (which compiles) is not timed. Not a test: nothing here asserts a time.
"""

import json
import sys
import tempfile
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import jaxchute as jc  # noqa: E402

ROWS = {
    "flowing_states(40, 22.5)": lambda i: jc.flowing_states(40.0, 22.5 + 1e-6 * i).tH,
    "solve(40, 22.5)": lambda i: jc.solve(40.0, 22.5 + 1e-6 * i).tH,
    "flowing_states(100, 22.5)": lambda i: jc.flowing_states(100.0, 22.5 + 1e-6 * i).tH,
    "h_stop(19.0), below theta_inf": lambda i: jc.h_stop(19.0 + 1e-6 * i),
    "h_stop(22.0), H_stop 10.6": lambda i: jc.h_stop(22.0 + 1e-6 * i),
    "h_stop(21.0), H_stop 19.1": lambda i: jc.h_stop(21.0 + 1e-6 * i),
    "hstop_curve, 8 angles 21-26 deg": lambda i: jc.hstop_curve(list(CURVE_DEG + 1e-6 * i)),
    # the same angles by a user's vmap of h_stop: every lane runs every step of the search
    "vmap(h_stop), 8 angles 21-26 deg": lambda i: VMAPPED_H_STOP(
        jnp.asarray(CURVE_DEG) + 1e-6 * i
    ),
    # multiple shooting: a thick state, a thick layer's threshold, the thick-layer limit
    "solve(400, 22.0)": lambda i: jc.solve(400.0, 22.0 + 1e-6 * i).tH,
    "h_stop(20.1), H_stop 60": lambda i: jc.h_stop(20.1 + 1e-6 * i),
    "theta_c()": lambda i: jc.theta_c(jc.Params(b=0.111 + 1e-9 * i)).theta_c_deg,
    # their derivatives w.r.t. the input and every parameter (jax.grad, as a user calls it)
    "grad h_stop(20.1), H_stop 60": lambda i: jax.grad(jc.h_stop, argnums=(0, 1))(
        20.1 + 1e-6 * i, jc.Params()
    ),
    "grad theta_stop(300)": lambda i: jax.grad(jc.theta_stop, argnums=(0, 1))(
        300.0 + 1e-6 * i, jc.Params()
    ),
    "grad theta_c()": lambda i: jax.grad(lambda p: jc.theta_c(p).theta_c_deg)(
        jc.Params(b=0.111 + 1e-9 * i)
    ),
    # profile sensitivities: the top velocity's gradient (a thin layer, a thick one)
    "grad solve(40, 22.5) v(H)": lambda i: jax.grad(
        lambda a: jc.solve(40.0, 22.5 + 1e-6 * i, jc.Params(a=a)).v[-1]
    )(1.3),
    "grad solve(300, 22.0) v(H)": lambda i: jax.grad(
        lambda a: jc.solve(300.0, 22.0 + 1e-6 * i, jc.Params(a=a)).v[-1]
    )(1.3),
    # phase points (second look off): one thick layer, and a batch below theta_inf
    "phase_diagram(400, 22.0)": lambda i: (
        jc.phase_diagram(400.0, 22.0 + 1e-6 * i, second_look=False).tH
    ),
    "phase_diagram, 8 points at 19.5 deg (below theta_inf), H 20-1000": lambda i: (
        jc.phase_diagram(BELOW_H, 19.5 + 1e-6 * i, second_look=False).n_roots
    ),
}
CURVE_DEG = np.linspace(21.0, 26.0, 8)
VMAPPED_H_STOP = jax.jit(jax.vmap(lambda t: jc.h_stop(t, throw=False)))
BELOW_H = jnp.array([100.0, 160.0, 250.0, 400.0, 1000.0, 20.0, 40.0, 60.0])


def main():
    jc.enable_compilation_cache(tempfile.mkdtemp())
    out = {}
    words = (sys.argv[2] if len(sys.argv) > 2 else "").split(",")
    for name, f in ROWS.items():
        if not any(w in name for w in words):
            continue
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
