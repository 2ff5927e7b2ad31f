"""The work of the thick-layer fold continuations: Newton solves on the extended fold
system (`_thick_fold`), how many failed, and their iterations, for a few thresholds.

    PYTHONPATH=/path/to/checkout python benchmarks/thick_fold_work.py [OUT.json]

Counts, not times: they do not drift with the machine's load, so two checkouts can be
compared one after the other (a `git worktree` each). Each solve is counted through a
`jax.debug.callback` wrapped around `_newton.newton` as `_thick_fold` calls it (a
benchmark may reach into private modules; the package never does). Not a test.
"""

import json
import sys

import jax

jax.config.update("jax_enable_x64", True)
import jaxchute as jc  # noqa: E402
from jaxchute import _newton, _thick_fold  # noqa: E402

# the fits of the shipped laws (tests/fit_region.FITTED) and the b, z0 fit of
# forterre_pouliquen_2003_glass (fits/README.md)
POULIQUEN = dict(a=3.075, b=0.3443, beta=2.565, alpha0=0.05, z0=0.116)
FORTERRE = dict(a=4.704, b=0.5872, beta=2.488, alpha0=0.05, z0=0.1068)
BZ0 = dict(a=1.3, b=0.1470103838051288, beta=1.5, alpha0=0.05, z0=0.11714257427729542)

ROWS = {
    "h_stop(20.1)": lambda: jc.h_stop(20.1),
    "theta_stop(400)": lambda: jc.theta_stop(400.0),
    "theta_c()": lambda: jc.theta_c().theta_stop_deg,
    "theta_c, pouliquen fit": lambda: jc.theta_c(jc.Params(**POULIQUEN)).theta_stop_deg,
    "theta_c, forterre fit": lambda: jc.theta_c(jc.Params(**FORTERRE)).theta_stop_deg,
    "theta_c, b z0 fit": lambda: jc.theta_c(jc.Params(**BZ0)).theta_stop_deg,
    "theta_c(H=(160, 250, 1000)), b z0 fit": lambda: (
        jc.theta_c(jc.Params(**BZ0), H=(160.0, 250.0, 1000.0)).theta_stop_deg
    ),
    "theta_stop(210), b z0 fit": lambda: jc.theta_stop(210.0, jc.Params(**BZ0)),
}

_solves = []


def _counted(*args, **kwargs):
    state = _newton.newton(*args, **kwargs)
    jax.debug.callback(lambda k, c: _solves.append((int(k), bool(c))), state.k, state.converged)
    return state


def main():
    _thick_fold.newton = _counted
    out = {}
    for name, f in ROWS.items():
        _solves.clear()
        value = jax.block_until_ready(f())
        row = {
            "solves": len(_solves),
            "failed": sum(not c for _, c in _solves),
            "iterations": sum(k for k, _ in _solves),
            "value_deg_or_H": jax.numpy.atleast_1d(value).tolist(),
        }
        out[name] = row
        print(
            f"{name:40s} {row['solves']:3d} solves ({row['failed']:2d} failed), "
            f"{row['iterations']:4d} iterations"
        )
    if len(sys.argv) > 1:
        with open(sys.argv[1], "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
