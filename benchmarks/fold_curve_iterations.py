"""Newton's iterations per point of `fold_curve` (hstop_curve's continuation in theta) from
three starts: the previous point's fold, the secant through the two previous folds (the
package's start since 05c67f2) and the quadratic through three. Each start is given to the
fold Newton itself (`_folds._fold_newton`'s rule, called directly), at the paper's
parameters on the bench's angles (20.6-30 deg, 16 and 64 of them), and every answer is
checked against hstop_curve's fold. Also the time of hstop_curve on those angles and of
the chain's first point, a search from scratch (`h_stop` at the steepest angle).

    python benchmarks/fold_curve_iterations.py [OUT.json]

Not a test.
"""

import json
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute import _folds  # noqa: E402
from jaxchute._newton import Step, newton  # noqa: E402

P, OPTIONS = jc.Params(), jc.Options()


@jax.jit
def _iterations(u0, theta):
    """The fold Newton of `_folds._fold_newton` from u0: (iterations, answer)."""
    cap = jnp.array([1.0, 1.0])

    def linearise(v):
        jet = _folds.fold_system(v, theta, P, OPTIONS, "H")
        return jet.G, jet.J, jnp.asarray(True), (jet.J, jet.G)

    def capped(v, d, G, s):
        scale = 1.0 / jnp.maximum(1.0, jnp.max(jnp.abs(d) / cap))
        size = jnp.max(jnp.abs(scale * d))
        return Step(scale=scale, size=size, converged=size < 1e-11, reject=jnp.asarray(False))

    s = newton(linearise, capped, u0, OPTIONS.fold_iters, (jnp.eye(2), jnp.full(2, jnp.inf)))
    return s.k, s.u


def _best_time(f, n=7):
    f()
    times = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times)


def main(out=None):
    rows = {}
    for n in (16, 64):
        deg = np.linspace(20.6, 30.0, n)[::-1]  # the chain's order: steepest first
        r = jc.hstop_curve(deg, P, throw=False, full_output=True)
        u = np.stack([np.log(np.asarray(r.tH)), np.log(np.asarray(r.H_stop))], 1)
        th = np.deg2rad(deg)
        counts = {"previous": [], "secant": [], "quadratic": []}
        for i in range(3, n):
            a, b, c, x = th[i - 3], th[i - 2], th[i - 1], th[i]
            la = (x - b) * (x - c) / ((a - b) * (a - c))
            lb = (x - a) * (x - c) / ((b - a) * (b - c))
            lc = (x - a) * (x - b) / ((c - a) * (c - b))
            starts = {
                "previous": u[i - 1],
                "secant": u[i - 1] + (u[i - 1] - u[i - 2]) * (x - c) / (c - b),
                "quadratic": la * u[i - 3] + lb * u[i - 2] + lc * u[i - 1],
            }
            for name, start in starts.items():
                k, v = _iterations(jnp.asarray(start), x)
                assert np.allclose(np.asarray(v), u[i], rtol=0, atol=1e-9), (n, i, name)
                counts[name].append(int(k))
        curve_s = _best_time(lambda deg=deg: np.asarray(jc.hstop_curve(deg, P, throw=False)))
        first_s = _best_time(lambda deg=deg: float(jc.h_stop(float(deg[0]), P)))
        rows[n] = dict(
            iterations={k: sum(v) for k, v in counts.items()},
            points=n - 3,
            hstop_curve_ms=1e3 * curve_s,
            first_point_h_stop_ms=1e3 * first_s,
        )
        print(n, "angles:", rows[n], flush=True)
    if out:
        with open(out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main(*sys.argv[1:])
