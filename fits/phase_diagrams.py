"""Phase diagrams of the models fitted to the two experimental H_stop laws.

    python fits/phase_diagrams.py [dataset ...]   # after fits/fit_all.py; 2 min, 2 cores

For each dataset with a fit in fits/results/<dataset>/fit.json, on a grid of (H, theta):
jammed or flowing and the number of steady states (`jc.phase_diagram`), compared with
- the model's own threshold: theta_stop(H) point by point (the fold of the stable branch,
  up to H = 200) and the same fold followed as one curve (`jc.threshold_curve`, arclength
  continuation, its cusps and turning points marked),
- the digitised data the model was fitted to,
- the verdicts of the root scan alone (`second_look=False`): the points where the scan missed
  the stable state are marked.
Writes fits/results/<dataset>/phase_diagram.{png,csv,json}.
"""

import glob
import json
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute.plot import _plt  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
N_H, N_THETA = 24, 24


def theta_stop_points(params, H):
    out = [jc.theta_stop(h, params, full_output=True, throw=False) for h in H]
    return np.array([float(o.theta_stop_deg) for o in out])


def figure(name, H, theta, pd, scan, curve_H, curve_theta, walk, data, path):
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 5), sharey=True)
    flowing = np.asarray(pd.flowing)
    ax1.pcolormesh(
        theta,
        H,
        flowing.astype(float),
        shading="nearest",
        cmap="coolwarm",
        vmin=0,
        vmax=1,
        alpha=0.6,
    )
    missed = flowing & ~np.asarray(scan.flowing)
    TH, HH = np.meshgrid(theta, H)
    ax1.plot(
        TH[missed],
        HH[missed],
        "kx",
        ms=5,
        label=f"flowing, missed by the root scan alone ({int(missed.sum())})",
    )
    bad = np.asarray(pd.result._value) == jc.RESULTS.not_converged._value
    if bad.any():
        ax1.plot(TH[bad], HH[bad], "ms", ms=5, label=f"not_converged ({int(bad.sum())})")
    feature = np.asarray(walk.cusp | walk.theta_turn | walk.H_turn)
    for ax in (ax1, ax2):
        ax.plot(walk.theta_stop_deg, walk.H, "k-", lw=1.2, label="threshold curve (arclength)")
        ax.plot(curve_theta, curve_H, "k.", ms=4, label="theta_stop(H), point by point")
        if feature.any():
            ax.plot(walk.theta_stop_deg[feature], walk.H[feature], "r*", ms=8,
                    label="cusp / turning point")  # fmt: skip
        ax.plot(data.theta_deg, data.H_stop, "o", mfc="w", mec="k", label="data (fitted)")
        ax.set_yscale("log")
        ax.set_xlabel("theta (deg)")
    ax1.set_ylabel("H (grain diameters)")
    ax1.set_title(f"{name}: flowing (red) / jammed (blue)")
    ax1.legend(fontsize=7, loc="upper right")
    nr = np.where(
        np.asarray(pd.result._value) == jc.RESULTS.not_converged._value,
        np.nan,
        np.asarray(pd.n_roots, dtype=float),
    )
    m = ax2.pcolormesh(theta, H, nr, shading="nearest", cmap="viridis")
    fig.colorbar(m, ax=ax2).set_label("steady states found (H > 80: the stable one only)")
    ax2.set_title("number of steady states")
    for ax in (ax1, ax2):
        ax.set_xlim(theta[0], theta[-1])
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(fit_json):
    out_dir = os.path.dirname(fit_json)
    name = os.path.basename(out_dir)
    with open(fit_json) as f:
        fitted = json.load(f)
    params = jc.Params(**fitted["params"])
    data = jc.load_hstop_csv(os.path.join(HERE, fitted["data"]))
    t0 = time.time()
    H_lo = float(np.min(data.H_stop)) / 1.5  # the grid spans the data
    curve_H = np.geomspace(H_lo, 200.0, 28)
    H_grid = np.geomspace(H_lo, 120.0, N_H)
    curve_theta = theta_stop_points(params, curve_H)
    t_curve = time.time() - t0
    t0 = time.time()
    walk = jc.threshold_curve(params, H=(H_lo, 200.0), throw=False)
    t_walk = time.time() - t0
    lo = float(np.nanmin(curve_theta)) - 0.3
    hi = max(float(np.max(data.theta_deg)), float(np.nanmax(curve_theta))) + 0.5
    theta = np.linspace(lo, hi, N_THETA)
    HH, TH = np.meshgrid(H_grid, theta, indexing="ij")
    t0 = time.time()
    scan = jc.phase_diagram(HH, TH, params, second_look=False, progress=True)
    t_scan = time.time() - t0
    t0 = time.time()
    pd = jc.phase_diagram(HH, TH, params, progress=True)
    t_pd = time.time() - t0
    figure(
        name,
        H_grid,
        theta,
        pd,
        scan,
        curve_H,
        curve_theta,
        walk,
        data,
        os.path.join(out_dir, "phase_diagram.png"),
    )
    rows = np.column_stack(
        [
            HH.ravel(),
            TH.ravel(),
            np.asarray(pd.flowing).ravel(),
            np.asarray(pd.tH).ravel(),
            np.asarray(pd.n_roots).ravel(),
            np.asarray(scan.flowing).ravel(),
            np.asarray(pd.result._value).ravel(),
        ]
    )
    np.savetxt(
        os.path.join(out_dir, "phase_diagram.csv"),
        rows,
        delimiter=",",
        header="H,theta_deg,flowing,tH,n_roots,flowing_by_scan_alone,result_code",
        comments="",
        fmt=["%.6g", "%.6g", "%d", "%.12g", "%d", "%d", "%d"],
    )
    codes = np.asarray(pd.result._value).ravel()
    summary = dict(
        params=fitted["params"],
        points=int(codes.size),
        flowing=int(np.asarray(pd.flowing).sum()),
        flowing_by_scan_alone=int(np.asarray(scan.flowing).sum()),
        not_converged=int((codes == jc.RESULTS.not_converged._value).sum()),
        threshold_H=curve_H.tolist(),
        threshold_theta_deg=curve_theta.tolist(),
        threshold_walk=dict(
            status=jc.result_names(walk.result)[0],
            H=np.asarray(walk.H).tolist(),
            theta_stop_deg=np.asarray(walk.theta_stop_deg).tolist(),
            cusps=int(np.sum(np.asarray(walk.cusp))),
            turning_points=int(np.sum(np.asarray(walk.theta_turn | walk.H_turn))),
        ),
        wall_s=dict(
            threshold_points=t_curve,
            threshold_walk=t_walk,
            scan_alone=t_scan,
            with_second_look=t_pd,
        ),
    )
    with open(os.path.join(out_dir, "phase_diagram.json"), "w") as f:
        json.dump(summary, f, indent=1)
    print(name, {k: v for k, v in summary.items() if not k.startswith("threshold")})


if __name__ == "__main__":
    jc.enable_compilation_cache()
    only = sys.argv[1:]  # dataset names; default: every experimental fit
    for path in sorted(glob.glob(os.path.join(HERE, "results", "*", "fit.json"))):
        name = os.path.basename(os.path.dirname(path))
        if (name in only) if only else ("synthetic" not in name):
            run(path)
