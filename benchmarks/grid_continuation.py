"""Would a phase-diagram grid be cheaper solved by continuation from point to point? A
probe of the "cheap start" lever: along a row of angles at one thickness, each point's
stable state sought by Newton from the previous angle's stable state, from the line
through the previous two, or from the previous state's tangent of F = 0 in theta (the
scan's states: where the continuation fails, the scan
would be the fallback; 8 Newton steps, clipped to 0.05
in log tH, at the solver's tolerances) and its stability checked (the sign of the spectral
abscissa, as the scan's verdict does), point after point (`lax.map`); against the scan's
own verdicts (`phase_diagram(second_look=False)`), timed after compilation in one run.

    cd benchmarks && python grid_continuation.py OUT.json

Rows: theta_stop(H) + 0.4 ... + 7.9 deg in steps of 0.1, H = 10, 30, 60, at the paper's
parameters and at the fit of pouliquen_forterre_2002. Per row: the time per point of
each, how many points the continuation found a stable state at, and how many of those are
the scan's root. Not a test, and not the package's code: a measurement of a lever.
"""

import json
import sys
import time

import numpy as np
from phase_verdicts import SETS

ROW_H = (10.0, 30.0, 60.0)


def _row_program(jc):
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from jaxchute._shooting import shoot
    from jaxchute._stability import leading_eigenvalue_on_cells, steady_temperature_on_cells

    o = jc.Options()

    def newton(x0, H, th, p):
        def step(c, _):
            x, done = c
            s = shoot(x, H, th, p, o)
            dx = jnp.clip(-s.value / s.slope, -0.05, 0.05)
            return (
                jnp.where(done, x, x + dx),
                done | (jnp.abs(dx) < 1e-12 * (1 + jnp.abs(x))),
            ), None

        return jax.lax.scan(step, (x0, jnp.asarray(False)), None, length=8)[0]

    def row(H, thetas, p, x_prev):
        def point(args):
            th, x0 = args
            x, ok = newton(x0, H, th, p)
            t = steady_temperature_on_cells(x, H, th, p, o)
            return x, ok & (leading_eigenvalue_on_cells(t, H, th, p, sign_only=True) < 0)

        return jax.lax.map(point, (thetas, x_prev))

    def tangent_start(H, thetas, p, x_prev):
        """x at each angle predicted by the tangent of F = 0 at the previous angle's state:
        x_prev - F_theta / F_x * dtheta (one integration with two tangent directions)."""
        from jaxchute._kernel import integrate
        from jaxchute._shooting import THETA, X, _top, pack

        def one(th_prev, th, x0):
            U = jnp.eye(pack(x0, H, th_prev, p).shape[0])[jnp.array([X, THETA])]
            jet = integrate(_top(p), pack(x0, H, th_prev, p), U, 0.0, 1.0, o, order=1)
            return x0 - jet.first[1, 2] / jet.first[0, 2] * (th - th_prev)

        th_prev = jnp.concatenate([thetas[:1], thetas[:-1]])  # x_prev: at these angles
        return jax.vmap(one)(th_prev, thetas, x_prev)

    return eqx.filter_jit(row), eqx.filter_jit(tangent_start)


def main(out_path):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import jaxchute as jc

    row, tangent_start = _row_program(jc)
    out = {}
    for name in ("paper", "pouliquen"):
        p = jc.Params(**SETS[name])
        for H in ROW_H:
            theta = np.round(np.arange(0.4, 8.0, 0.1) + float(jc.theta_stop(H, p)), 4)
            Hs = np.full(theta.shape, H)
            scan = jc.phase_diagram(Hs, theta, p, second_look=False)  # compiles
            t0 = time.perf_counter()
            scan = jc.phase_diagram(Hs, theta, p, second_look=False)
            scan.flowing.block_until_ready()
            t_scan = (time.perf_counter() - t0) / len(theta)
            x = np.log(np.asarray(scan.tH))  # the scan's stable states (the fallback's)
            predictors = {
                "previous": x[:-1],  # the previous angle's stable state
                "secant": np.concatenate([x[:1], 2 * x[1:-1] - x[:-2]]),  # extrapolated
            }
            th_all = jnp.deg2rad(jnp.asarray(theta))
            x_before = np.concatenate([x[:1], x[:-1]])  # each angle's previous state
            tangent = tangent_start(jnp.asarray(H), th_all, p, jnp.asarray(x_before))
            predictors["tangent"] = np.asarray(tangent)[1:]  # not timed: one shot a point
            for tag, x_pred in predictors.items():
                th = jnp.deg2rad(jnp.asarray(theta[1:]))
                args = (jnp.asarray(H), th, p, jnp.asarray(x_pred))
                jax.block_until_ready(row(*args))  # compiles
                t0 = time.perf_counter()
                x_new, good = jax.block_until_ready(row(*args))
                t_row = (time.perf_counter() - t0) / (len(theta) - 1)
                good = np.asarray(good)
                same = np.abs(np.asarray(x_new) - x[1:]) < 1e-9
                r = {"points": len(theta) - 1, "continuation_ms": t_row * 1e3,
                     "scan_ms": t_scan * 1e3, "stable_found": int(good.sum()),
                     "the_scans_root": int(np.sum(good & same))}  # fmt: skip
                out[f"{name}_H{H:g}_{tag}"] = r
                line = (
                    f"{name}, H = {H:g}, from the {tag}: continuation "
                    f"{r['continuation_ms']:.1f} ms a point, scan {r['scan_ms']:.1f} ms; a "
                    f"stable state found at {r['stable_found']} of {r['points']}, the scan's "
                    f"root at {r['the_scans_root']}"
                )
                print(line, flush=True)
    with open(out_path, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1])
