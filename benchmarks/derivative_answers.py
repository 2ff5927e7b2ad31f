"""Derivatives and fits, saved to compare two checkouts; then compared (as
`threshold_answers.py` does for the thresholds themselves).

    PYTHONPATH=/path/to/checkout python benchmarks/derivative_answers.py OUT.npz
    PYTHONPATH=/path/to/checkout python benchmarks/derivative_answers.py OUT.npz --thick-only
    python benchmarks/derivative_answers.py --compare OLD.npz NEW.npz

Saved: `jax.grad` of h_stop (22 and 25 deg) and of theta_stop (H = 5 and 20) w.r.t. the
input and every `Params` leaf, at the paper's parameters and at the two fits of
fits/README; at the paper's parameters those of thick thresholds (multiple shooting:
theta_stop(300), h_stop(20.1) with H_stop 60, theta_c; `--thick-only`: these alone);
`sensitivity` at 21, 22 and 25 deg; and the default fit (`b`, `z0` free) of
each shipped dataset: chi2, steps, repairs, the fitted parameters, their errors, the model
at the data and theta_c. About 3 minutes. A fit converges to its tolerances, not to the
last bit: a change of the fit's arithmetic shows as differences of about 1e-12 in its
parameters and 1e-11 in its errors. Not a test: it checks a change against the code before
it, not against an oracle.
"""

import pathlib
import sys

import numpy as np
import threshold_answers
from threshold_answers import FITS, _flat

DATASETS = ("pouliquen_forterre_2002_glass", "forterre_pouliquen_2003_glass", "synthetic_jaxchute")
ROOT = pathlib.Path(__file__).resolve().parent.parent


def _gradients(jax, jc, out):
    for i, p in enumerate([jc.Params()] + [jc.Params(**f) for f in FITS]):
        for th in (22.0, 25.0):
            g = jax.grad(jc.h_stop, argnums=(0, 1))(th, p)
            out[f"{i}_grad_h_stop_{th}"] = _flat(jax, g)
        for H in (5.0, 20.0):
            g = jax.grad(jc.theta_stop, argnums=(0, 1))(H, p)
            out[f"{i}_grad_theta_stop_{H}"] = _flat(jax, g)
    s = jc.sensitivity([21.0, 22.0, 25.0])
    out["sensitivity"] = np.array([np.asarray(s.derivative[k]) for k in sorted(s.derivative)])


def _thick_gradients(jax, jc, out):
    p = jc.Params()
    out["grad_theta_stop_300"] = _flat(jax, jax.grad(jc.theta_stop, argnums=(0, 1))(300.0, p))
    out["grad_h_stop_20.1"] = _flat(jax, jax.grad(jc.h_stop, argnums=(0, 1))(20.1, p))
    out["grad_theta_c"] = _flat(jax, jax.grad(lambda q: jc.theta_c(q).theta_c_deg)(p))


def _fits(jax, jc, out):
    for name in DATASETS:
        r = jc.fit(ROOT / "fits" / f"{name}.csv")
        fitted = [float(getattr(r.params, n)) for n in ("a", "b", "beta", "alpha0", "z0")]
        errors = [r.stderr[k] for k in sorted(r.stderr)]
        out[f"fit_{name}"] = np.array([r.chi2, r.n_steps, r.n_repairs] + fitted + errors)
        out[f"fit_{name}_model"] = np.append(np.ravel(r.model), r.theta_c_deg)
        print(f"{name}: {r.n_steps} steps, chi2 {r.chi2:.12g}", flush=True)


if __name__ == "__main__":
    thick_only = "--thick-only" in sys.argv[2:]
    threshold_answers.main(
        (_thick_gradients,) if thick_only else (_gradients, _thick_gradients, _fits)
    )
