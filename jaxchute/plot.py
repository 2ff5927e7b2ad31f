"""Figures of jaxchute results (matplotlib, imported lazily; never jitted)."""

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _plain_ticks(axis):
    """Plain numbers (2, 5, 10, 20, 50) on a log axis, no minor labels."""
    from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

    axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(ScalarFormatter())
    axis.set_minor_formatter(NullFormatter())


def profiles_figure(sols, labels, path, title=""):
    """Four panels: t, phi, p/sigma and v against z for one or more solutions; beside each
    velocity profile, Bagnold's vmax (1 - (1 - z/H)^1.5) with the same vmax (dotted)."""
    plt = _plt()
    fig, ax = plt.subplots(1, 4, figsize=(15, 4), sharey=True)
    for sol, lab in zip(sols, labels):
        z = np.asarray(sol.z)
        ax[0].plot(np.asarray(sol.t), z, label=lab)
        ax[1].plot(np.asarray(sol.phi), z, label=lab)
        ax[2].plot(np.asarray(sol.p), z, label=f"p {lab}")
        ax[2].plot(np.asarray(sol.sigma), z, "--", label=f"sigma {lab}")
        if sol.v is not None:
            v = np.asarray(sol.v)
            line = ax[3].plot(v, z, label=lab)[0]
            s = z / z[-1]  # Bagnold's profile with the same vmax, for comparison
            ax[3].plot(v[-1] * (1 - (1 - s) ** 1.5), z, ":", color=line.get_color(), lw=1)
    names = ["temperature t", "density phi", "p (solid), sigma (dashed)", "v (dotted: Bagnold)"]
    for a, name in zip(ax, names):
        a.set_xlabel(name)
        a.grid(alpha=0.3)
    ax[0].set_ylabel("z (grain diameters)")
    ax[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig2_figure(temp, dens, H, path):
    """The paper's Fig. 2: normalised temperature t/t(0) and density against z/H."""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(6, 8))
    for th, sol in temp:
        ax[0].plot(np.asarray(sol.z) / H, np.asarray(sol.t) / float(sol.t[0]), label=f"{th:g} deg")
    for th, sol in dens:
        ax[1].plot(np.asarray(sol.z) / H, np.asarray(sol.phi), label=f"{th:g} deg")
    ax[0].set_ylabel("t(z)/t(0)")
    ax[1].set_ylabel("phi = rho/rho_c")
    for a in ax:
        a.set_xlabel("z/H")
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    ax[0].set_title(f"Stable flowing states, H = {H:g} (cf. paper Fig. 2)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def velocity_figure(vel, H, path):
    """v/vmax against z/H with Bagnold's 1 - (1 - z/H)**1.5, and the difference from it."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.5), sharey=True)
    s = np.linspace(0, 1, 201)
    ax[0].plot(1 - (1 - s) ** 1.5, s, "k--", lw=2, label="Bagnold 1-(1-z/H)^1.5")
    ax[1].axvline(0.0, color="k", ls="--", lw=1)
    for th, sol in vel:
        v, z = np.asarray(sol.v), np.asarray(sol.z) / H
        line = ax[0].plot(v / v[-1], z, label=f"{th:g} deg")[0]
        ax[1].plot(v / v[-1] - (1 - (1 - z) ** 1.5), z, color=line.get_color())
    ax[0].set_xlabel("v/vmax")
    ax[0].set_ylabel("z/H")
    ax[0].set_title(f"Velocity profiles, H = {H:g}")
    ax[0].legend(fontsize=8)
    ax[1].set_xlabel("v/vmax - (1 - (1 - z/H)^1.5)")
    ax[1].set_title("difference from Bagnold's profile")
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _laws_on(ax, theta_deg):
    """The published H_stop laws of glass beads over the angles `theta_deg` (black)."""
    from ._laws import HSTOP_LAWS

    fine = np.linspace(np.min(theta_deg), np.max(theta_deg), 400)
    for (name, law), style in zip(HSTOP_LAWS.items(), ("--", ":")):
        h = law(fine)
        ok = np.isfinite(h) & (h > 0)
        ax.plot(fine[ok], h[ok], style, color="k", lw=1.2, label=f"experiment: {name}")


def hstop_figure(
    theta_deg, H_stop, theta_inf_deg, theta_c_deg, path, title="", laws=True, fold_curve=None
):
    """H_stop(theta) (the paper's Fig. 1) with theta_inf and theta_c marked, beside the
    published laws of glass beads (`laws=True`; in grain diameters, d = 0.5 mm). With
    `fold_curve` (a `ThresholdCurve`), the curve walked by arclength continuation is drawn
    through the points, its multiple-shooting part and any cusp or turning point marked."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    th = np.asarray(theta_deg)
    H = np.asarray(H_stop)
    fin = np.isfinite(H)
    ax.plot(th[fin], H[fin], "o" if fold_curve is not None else "o-", ms=3,
            label="model H_stop(theta) (hstop_curve)")  # fmt: skip
    if fold_curve is not None:
        _fold_curve_on(ax, fold_curve)
    if laws:
        _laws_on(ax, th)
    ax.axvline(theta_inf_deg, color="r", ls="--", label=f"theta_inf = {theta_inf_deg:.3f} deg")
    if theta_c_deg is not None and np.isfinite(theta_c_deg):
        ax.axvline(theta_c_deg, color="g", ls=":", label=f"theta_c ~ {theta_c_deg:.3f} deg")
    ax.set_xlabel("theta (deg)")
    ax.set_ylabel("H_stop (grain diameters)")
    ax.set_yscale("log")
    top = np.nanmax(H[fin]) if fin.any() else 100.0
    if fold_curve is not None and fold_curve.H.shape[0]:
        top = max(top, float(np.max(fold_curve.H)) / 2)
    ax.set_ylim(0.5, 3 * top)
    ax.set_title(title or "Jamming threshold (cf. paper Fig. 1)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fold_curve_on(ax, curve):
    """The threshold curve (theta_stop, H): single shooting's walk as a line, multiple
    shooting's points as squares, cusps and turning points as crosses."""
    H, th = np.asarray(curve.H), np.asarray(curve.theta_stop_deg)
    ms = np.asarray(curve.multiple_shooting)
    ax.plot(th, H, "-", color="C1", lw=1, label="fold curve (threshold_curve)")
    if ms.any():
        ax.plot(th[ms], H[ms], "s", color="C1", ms=3, mfc="none", label="  multiple shooting")
    elsewhere = np.asarray(curve.birth) & ~np.asarray(curve.threshold)
    if elsewhere.any():
        ax.plot(th[elsewhere], H[elsewhere], ".", color="C3", ms=4, label="  not theta_stop")
    feature = np.asarray(curve.cusp | curve.theta_turn | curve.H_turn)
    if feature.any():
        ax.plot(th[feature], H[feature], "x", color="k", ms=6, label="cusp / turning point")


def phase_map_figure(H, theta_deg, n_roots, flowing, path, hstop=None, every_root_sought=None):
    """(H, theta) map: jammed / flowing, coloured by the number of steady states, with the
    threshold curve `hstop = (theta_deg, H_stop)` drawn over it when given. Cells where
    `every_root_sought` is False (thick layers: the stable state alone; a stable state the
    scan missed, found by the second look without its partner) are hatched."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 5))
    nr = np.where(np.asarray(flowing), np.asarray(n_roots), -1)
    top = max(int(nr.max()), 1)
    cmap = plt.get_cmap("viridis", top + 2)
    m = ax.pcolormesh(
        np.asarray(theta_deg),
        np.asarray(H),
        nr,
        shading="nearest",
        cmap=cmap,
        vmin=-1.5,
        vmax=top + 0.5,
    )
    cb = fig.colorbar(m, ax=ax, ticks=range(-1, top + 1))
    cb.set_label("flowing: number of steady states (-1: jammed)")
    if hstop is not None:
        th, hs = (np.asarray(x) for x in hstop)
        ok = np.isfinite(hs)
        ax.plot(th[ok], hs[ok], "w-", lw=2, label="H_stop(theta) (fold of the stable branch)")
    handles = []
    alone = None if every_root_sought is None else ~np.asarray(every_root_sought, dtype=bool)
    if alone is not None and alone.any() and min(alone.shape) > 1:
        from matplotlib.patches import Patch

        ax.contourf(
            np.asarray(theta_deg), np.asarray(H), alone.astype(float), levels=[0.5, 1.5],
            colors="none", hatches=["//"],
        )  # fmt: skip
        label = "stable state alone (count incomplete)"
        handles.append(Patch(facecolor="none", hatch="//", label=label))
    handles = ax.get_legend_handles_labels()[0] + handles
    if handles:
        ax.legend(handles=handles, fontsize=8, loc="upper right")
    ax.set_xlabel("theta (deg)")
    ax.set_ylabel("H (grain diameters)")
    step = np.diff(np.log(np.asarray(H, dtype=float)))
    if step.size > 1 and np.allclose(step, step[0]):
        ax.set_yscale("log")  # a geometric grid of thicknesses (reproduce's), log cells
        _plain_ticks(ax.yaxis)
    if float(np.max(H)) > float(np.min(H)):  # one thickness: matplotlib's own margin
        ax.set_ylim(float(np.min(H)), float(np.max(H)))
    ax.set_title("Phase diagram: jammed below H_stop, flowing above")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def vmax_figure(rows, path):
    """vmax against H on log axes, per angle, with its fitted vmax = (2/3) A_v
    sqrt(sin theta) H**1.5 (the H^1.5 line), and each point's deviation from that line."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    for th, H, vmax, A_v in rows:
        H = np.asarray(H)
        law = (2 / 3) * A_v * np.sqrt(np.sin(np.deg2rad(th))) * H**1.5
        line = ax[0].loglog(H, vmax, "o", ms=4, label=f"{th:g} deg, A_v = {A_v:.3f}")[0]
        ax[0].loglog(H, law, "-", color=line.get_color(), lw=1)
        ax[1].semilogx(H, vmax / law - 1, "o-", ms=4, color=line.get_color())
    ax[0].set_xlabel("H (grain diameters)")
    ax[0].set_ylabel("vmax (units of k sqrt(g d))")
    ax[0].set_title("vmax and the H^1.5 line (2/3) A_v sqrt(sin theta) H^1.5")
    ax[0].legend(fontsize=8)
    ax[1].axhline(0.0, color="k", lw=1)
    ax[1].set_xlabel("H (grain diameters)")
    ax[1].set_ylabel("vmax / H^1.5 line - 1")
    ax[1].set_title("deviation from the H^1.5 law")
    for a in ax:
        a.grid(alpha=0.3, which="both")
        _plain_ticks(a.xaxis)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def flow_rule_figure(rows, path, k=1.0):
    """Pouliquen's flow rule: the Froude number u/sqrt(g H) of the depth-averaged velocity
    against H/H_stop(theta), beside the glass beads' line u/sqrt(g H) = 0.136 H/H_stop.
    `rows` hold the model's u/sqrt(H) in units of k sqrt(g d) (H in grain diameters), so
    the Froude number is k times it: k = rho_c d^3/eta0 is not given by the paper, and the
    figure states the value used."""
    from ._laws import FLOW_RULE_BETA

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    top = 0.0
    for th, ratio, u_scaled in rows:
        ax.plot(ratio, k * np.asarray(u_scaled), "o-", ms=3, label=f"model, {th:g} deg")
        top = max(top, float(np.max(ratio)))
    x = np.linspace(0.0, top, 50)
    ax.plot(x, FLOW_RULE_BETA * x, "k--", lw=1.5, label="experiment: 0.136 H/H_stop (glass)")
    ax.set_xlabel("H / H_stop(theta)")
    ax.set_ylabel("Froude number u / sqrt(g H)")
    ax.set_title(f"Flow rule: model (velocities with k = {k:g}) against experiment")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fit_figure(fit, curve_theta, curve_H, start_H, path):
    """Data against the fitted H_stop(theta) curve (and the starting one), theta_inf and
    theta_c of the fitted model marked; unreachable points drawn as open symbols."""
    plt = _plt()
    d = fit.data
    fig, ax = plt.subplots(1, 3, figsize=(17, 4.5))
    for a, logy in zip(ax[:2], (False, True)):
        reach = ~np.asarray(fit.unreachable)
        a.plot(d.theta_deg[reach], d.H_stop[reach], "ko", label=f"data: {d.name}")
        if (~reach).any():
            a.plot(
                d.theta_deg[~reach],
                d.H_stop[~reach],
                "o",
                mfc="none",
                mec="r",
                label="at/below the fitted model's limit",
            )
        a.plot(curve_theta, start_H, ":", color="gray", label="start")
        a.plot(curve_theta, curve_H, "-", color="C0", label="fit")
        a.axvline(fit.theta_inf_deg, color="C3", ls="--", lw=1, label="theta_inf (fit)")
        if np.isfinite(fit.theta_c_deg):
            a.axvline(fit.theta_c_deg, color="C2", ls="-.", lw=1, label="theta_c (fit)")
        a.set_xlabel("theta (deg)")
        a.set_ylabel("H_stop (grain diameters)")
        if logy:
            a.set_yscale("log")
        a.grid(alpha=0.3)
    top = max(float(np.nanmax(d.H_stop)) * 1.5, 5.0)
    ax[0].set_ylim(0, top)
    ax[0].legend(fontsize=8)
    _residual_panel(ax[2], fit)
    free = ", ".join(f"{n} = {float(getattr(fit.params, n)):.4g}" for n in fit.free)
    fig.suptitle(f"fit ({fit.residual} residual): {free}; rms misfit {fit.misfit_rms:.3g}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def profile_figure(fit, path):
    """The profile likelihood of each free parameter (`FitResult.profiles`): the rise of
    chi2, minimised over the other parameters, against the parameter, beside the
    Gauss-Newton parabola ((p - p_fit)/stderr)^2; the 68 % interval ends where it reaches 1."""
    plt = _plt()
    names = list(fit.profiles)
    fig, axes = plt.subplots(1, len(names), figsize=(4.5 * len(names), 4), squeeze=False)
    for a, name in zip(axes[0], names):
        values, rise = fit.profiles[name]
        best, sd = float(getattr(fit.params, name)), fit.stderr[name]
        a.plot(values, rise, "o", ms=5, label="profile: refits of the edge search")
        x = np.linspace(np.min(values), np.max(values), 200)
        a.plot(x, ((x - best) / sd) ** 2, "--", color="gray", label="Gauss-Newton parabola")
        a.axhline(1.0, color="C3", lw=1, label="68 % (rise of 1)")
        for end in fit.intervals.get(name, ()):
            if np.isfinite(end) and np.min(values) <= end <= np.max(values):
                a.axvline(end, color="C3", ls=":", lw=1)
        a.set_xlabel(name)
        a.set_ylabel("rise of chi2 (units of the interval)")
        a.set_ylim(-0.1, max(2.0, min(float(np.nanmax(rise)), 6.0)))
        a.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"profile likelihood: {fit.data.name}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _residual_panel(a, fit):
    """model - data at each point, with the data's error bars where they carry some."""
    d = fit.data
    sigma = d.sigma_theta_deg if fit.residual == "theta" else d.sigma_H
    if sigma is not None and fit.residual == "H":
        sigma = sigma / d.H_stop  # in log H
    a.errorbar(d.theta_deg, fit.residuals, yerr=sigma, fmt="ko", ms=4, capsize=2)
    a.axhline(0.0, color="C0", lw=1)
    a.set_xlabel("theta (deg)")
    unit = "theta_stop(H_i) - theta_i (deg)" if fit.residual == "theta" else "log H_stop - log H_i"
    a.set_ylabel(f"residual: {unit}")
    a.set_title(f"residuals (rms {fit.misfit_rms:.3g})", fontsize=10)
    a.grid(alpha=0.3)


def loss_figure(history, path, fit=None):
    """The loss against the optimiser step on a log axis, with where (and why) the fit
    stopped marked."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.semilogy(np.arange(1, len(history) + 1), history)
    if fit is not None and len(history):  # where the fit stopped, and why
        label = ("converged: " if fit.converged else "stopped: ") + fit.message.split(";")[0]
        ax.semilogy([len(history)], [history[-1]], "o", color="C3", label=label)
        ax.legend(fontsize=7)
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("loss (mean squared weighted residual)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def sensitivity_figure(sens, path, title="", names=None):
    """Elasticities (param/H_stop) dH_stop/dparam of the parameters `names` (default all;
    a fit passes its free ones), and H_stop along the curve beside the glass-bead laws."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    th = np.asarray(sens.theta_deg)
    for name, e in sens.elasticity.items():
        if names is not None and name not in names:
            continue
        ax[0].plot(th, e, label=name)
    ax[0].axhline(0, color="k", lw=0.5)
    ax[0].set_xlabel("theta (deg)")
    ax[0].set_ylabel("elasticity (p/H_stop) dH_stop/dp")
    ax[0].legend(fontsize=8)
    ax[0].grid(alpha=0.3)
    ax[1].semilogy(th, np.asarray(sens.H_stop), label="model")
    _laws_on(ax[1], th)
    ax[1].set_xlabel("theta (deg)")
    ax[1].set_ylabel("H_stop (grain diameters)")
    ax[1].legend(fontsize=7)
    ax[1].grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
