"""`phase_diagram` in lock-step lanes on points below theta_inf: six points (four of them
thick layers), chunks of 6 in lanes of 3, with and without the second look, then with
lanes = 1 (the CPU's default), each timed from the call to its answer (the first call of a
configuration compiles its program: run twice, the second time is the work).

    PYTHONPATH=CHECKOUT python benchmarks/lockstep_skips.py [OUT.json]

Before 86e559e a lane below theta_inf in a vmapped group computed its own point, every loop
of the thick path running to its limit. Not a test.
"""

import json
import sys
import tempfile
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxchute as jc  # noqa: E402

H = jnp.array([100.0, 400.0, 1000.0, 300.0, 5.0, 160.0])
THETA = jnp.array([19.5, 19.0, 18.5, 19.79, 19.0, 18.1])  # all below theta_inf = 19.7906


def main(out=None):
    jc.enable_compilation_cache(tempfile.mkdtemp())
    rows = []
    for lanes in (3, 1):
        for second_look in (False, True):
            times = []
            for _ in range(2):
                t = time.perf_counter()
                pd = jc.phase_diagram(H, THETA, chunk_size=6, lanes=lanes, second_look=second_look)
                flowing = np.asarray(pd.flowing)
                times.append(time.perf_counter() - t)
            rows.append(
                dict(lanes=lanes, second_look=second_look, seconds=times,
                     flowing=flowing.tolist(), results=jc.result_names(pd.result))
            )  # fmt: skip
            print(rows[-1], flush=True)
    if out:
        with open(out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main(*sys.argv[1:])
