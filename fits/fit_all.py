"""Fit every shipped dataset and write fits/results/<dataset>/ and fits/results/table.md.

    python fits/fit_all.py

Each fit is `jaxchute fit fits/<dataset>.csv --out fits/results/<dataset> [--free ...]`
(residual in angle, profile-likelihood intervals): the CLI's default free parameters, b and
z0, for the two experimental laws (with a and beta free too they leave a combination of a
and beta undetermined, and the fit creeps along it); all four for the synthetic set, which
was made at known a, b, beta and z0 with noise small enough to determine them.
"""

import glob
import json
import os

from jaxchute.cli import main

HERE = os.path.dirname(os.path.abspath(__file__))
NAMES = ("a", "b", "beta", "z0")
FREE = {"synthetic_jaxchute": "a,b,beta,z0"}  # the others: the CLI's default


def _value(d, n):
    v = d["params"][n]
    if n not in d["free"]:
        return f"{v:.4g} (fixed)"
    lo, hi = d["intervals"].get(n, ("nan", "nan"))
    return f"{v:.4g} +- {d['stderr'][n]:.2g} [{float(lo):.4g}, {float(hi):.4g}]"


def table(rows):
    head = "| dataset | n | free | " + " | ".join(NAMES)
    head += " | rms misfit (deg) | chi2/dof | AIC | theta_c (deg) | converged | steps | wall s |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for name, d in rows:
        vals = " | ".join(_value(d, n) for n in NAMES)
        dof = d["n_points"] - len(d["free"])
        lines.append(
            f"| {name} | {d['n_points']} | {','.join(d['free'])} | {vals} | "
            f"{d['misfit_rms']:.3g} | {d['chi2'] / dof:.3g} | {d['aic']:.3g} | "
            f"{d['theta_c_deg']:.3f} | {d['converged']} | {d['n_steps']} | "
            f"{d['wall_time_s']:.0f} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    rows = []
    for path in sorted(glob.glob(os.path.join(HERE, "*.csv"))):
        stem = os.path.splitext(os.path.basename(path))[0]
        out = os.path.join(HERE, "results", stem)
        free = ["--free", FREE[stem]] if stem in FREE else []
        main(["fit", os.path.relpath(path), "--out", os.path.relpath(out), *free])
        with open(os.path.join(out, "fit.json")) as f:
            rows.append((stem, json.load(f)))
    with open(os.path.join(HERE, "results", "table.md"), "w") as f:
        f.write(table(rows))
    print(table(rows))
