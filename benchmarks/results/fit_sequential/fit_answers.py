"""Two fits of shipped datasets at one checkout, as JSON (parameters, chi2, standard errors,
theta_c, steps): `PYTHONPATH=CHECKOUT python fit_answers.py CACHE_DIR > OUT.json`. The
probe behind answers_vmap.json and answers_sequential.json (README.md here). Not a test."""

import json
import pathlib
import sys

import jax

jax.config.update("jax_enable_x64", True)
import jaxchute as jc  # noqa: E402

FITS = pathlib.Path(__file__).resolve().parents[3] / "fits"
jc.enable_compilation_cache(sys.argv[1])
out = {}
for name, free in (
    ("forterre_pouliquen_2003_glass", ("b", "z0")),
    ("pouliquen_forterre_2002_glass", ("a", "b", "z0")),
):
    r = jc.fit(FITS / f"{name}.csv", free=free)
    out[name] = dict(
        params={n: float(getattr(r.params, n)) for n in free},
        chi2=float(r.chi2),
        steps=int(r.n_steps) if hasattr(r, "n_steps") else None,
        stderr={n: float(r.stderr[n]) for n in free},
        theta_c=float(r.theta_c_deg),
        converged=bool(r.converged),
    )
print(json.dumps(out))
