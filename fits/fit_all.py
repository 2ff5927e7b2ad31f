"""Fit every shipped dataset and write fits/results/<dataset>/ and fits/results/table.md.

    python fits/fit_all.py

Each fit is `jaxchute fit fits/<dataset>.csv --out fits/results/<dataset>` (free a, b, beta,
z0 from the paper's defaults; residual in angle).
"""

import glob
import json
import os

from jaxchute.cli import main

HERE = os.path.dirname(os.path.abspath(__file__))
NAMES = ("a", "b", "beta", "z0")


def table(rows):
    head = (
        "| dataset | n | " + " | ".join(NAMES) + " | rms misfit (deg) | chi2/dof | theta_c (deg) "
    )
    head += "| weakest GN eigenvalue (eigenvector a, b, beta, z0) | steps | wall (compile) s |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for name, d in rows:
        p, e = d["params"], d["stderr"]
        vals = " | ".join(f"{p[n]:.4g} +- {e[n]:.2g}" for n in NAMES)
        ev = d["gn_eigenvalues"][0]
        vec = ", ".join(f"{row[0]:+.2f}" for row in d["gn_eigenvectors"])
        dof = d["n_points"] - len(d["free"])
        lines.append(
            f"| {name} | {d['n_points']} | {vals} | {d['misfit_rms']:.3g} | "
            f"{d['chi2'] / dof:.3g} | {d['theta_c_deg']:.3f} | {ev:.2g} ({vec}) | "
            f"{d['n_steps']} | {d['wall_time_s']:.0f} ({d['compile_time_s']:.0f}) |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    rows = []
    for path in sorted(glob.glob(os.path.join(HERE, "*.csv"))):
        stem = os.path.splitext(os.path.basename(path))[0]
        out = os.path.join(HERE, "results", stem)
        main(["fit", os.path.relpath(path), "--out", os.path.relpath(out)])
        with open(os.path.join(out, "fit.json")) as f:
            rows.append((stem, json.load(f)))
    with open(os.path.join(HERE, "results", "table.md"), "w") as f:
        f.write(table(rows))
    print(table(rows))
