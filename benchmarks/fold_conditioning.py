"""The fold conditioning check's error estimate against the error it estimates.

    python benchmarks/fold_conditioning.py [OUT.json]

At each fold (theta_stop at fixed H; h_stop at fixed theta for the last rows) this prints
`_folds.fold_error` (F at the fold integrated at a tenth of the tolerances, over F_y), the
error of the threshold measured against the same search at rtol 1e-13, and their ratio
(docs/numerics.md, "Conditioning", quotes it). Not a test.
"""

import json
import math
import sys

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute import _folds  # noqa: E402

SETS = {
    "paper": {},
    "fit1": dict(a=4.704, b=0.5872, beta=2.488, alpha0=0.05, z0=0.1068),
    "fit2": dict(a=3.075, b=0.3443, beta=2.565, alpha0=0.05, z0=0.116),
    "wide_birth": dict(
        a=1.0,
        b=0.7357588823428847,
        beta=3.6463019596023134,
        alpha0=0.007450037173780201,
        z0=0.7357588823428847,
    ),
    "swallowtail": dict(a=1.178, b=0.9057, beta=2.9133, z0=0.6459, alpha0=0.0423),
    # a thin steep layer's fold that the looser estimate flagged (the slow suite, 2026-12-23)
    "thin_steep": dict(
        a=1.0,
        b=0.09813748743154316,
        beta=1.7361800737231294,
        alpha0=0.06489298310360521,
        z0=0.09497586569630381,
    ),
}
THETA_STOP = [("paper", H) for H in (2.0, 5.0, 20.0, 40.0)]
THETA_STOP += [(s, H) for s in ("fit1", "fit2") for H in (5.0, 20.0, 40.0)]
THETA_STOP += [("wide_birth", 20.0)] + [("swallowtail", H) for H in (14.8, 15.0, 15.2)]
H_STOP = [("paper", th) for th in (22.0, 30.0, 60.0, 80.0)]
H_STOP += [("thin_steep", 39.64704115393882)]


def _program(mode, options):
    def run(fixed, params):
        u, ok, _, result = _folds.solve_fold(fixed, params, options, mode)
        J = _folds.fold_system(u, fixed, params, options, mode).J
        return u, ok, _folds.fold_error(u, J, fixed, params, options, mode), result._value

    return jax.jit(run)


def main(out=None):
    tight = jc.Options(rtol=1e-13, atol=1e-15)
    rows = []
    for mode, cases in (("theta", THETA_STOP), ("H", H_STOP)):
        default, reference = _program(mode, jc.Options()), _program(mode, tight)
        for name, value in cases:
            fixed = jnp.asarray(value if mode == "theta" else math.radians(value))
            params = jc.Params(**SETS[name])
            u, ok, err, result = default(fixed, params)
            u_ref, ok_ref, _, _ = reference(fixed, params)
            y, y_ref = float(u[1]), float(u_ref[1])
            actual = abs(y - y_ref) if mode == "H" else abs(y - y_ref) / abs(y_ref)
            row = dict(
                set=name,
                mode=mode,
                fixed=value,
                ok=bool(ok) and bool(ok_ref),
                status=int(result),
                estimate=float(err),
                measured=actual,
                ratio=float(err) / actual if actual > 0 else math.inf,
            )
            rows.append(row)
            what = f"theta_stop({value:g})" if mode == "theta" else f"h_stop({value:g} deg)"
            print(
                f"{name:12s} {what:18s} estimate {row['estimate']:.2e}"
                f"  measured {row['measured']:.2e}  ratio {row['ratio']:.1f}"
                f"  status {row['status']}  ok {row['ok']}",
                flush=True,
            )
    if out:
        with open(out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
