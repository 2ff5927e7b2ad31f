"""Figures of jaxchute results (matplotlib, imported lazily; never jitted)."""

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def profiles_figure(sols, labels, path, title=""):
    """Four panels: t, phi, p/sigma and v against z for one or more solutions."""
    plt = _plt()
    fig, ax = plt.subplots(1, 4, figsize=(15, 4), sharey=True)
    for sol, lab in zip(sols, labels):
        z = np.asarray(sol.z)
        ax[0].plot(np.asarray(sol.t), z, label=lab)
        ax[1].plot(np.asarray(sol.phi), z, label=lab)
        ax[2].plot(np.asarray(sol.p), z, label=f"p {lab}")
        ax[2].plot(np.asarray(sol.sigma), z, "--", label=f"sigma {lab}")
        if sol.v is not None:
            ax[3].plot(np.asarray(sol.v), z, label=lab)
    for a, name in zip(ax, ["temperature t", "density phi", "p (solid), sigma (dashed)", "v"]):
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
    """v/vmax against z/H with Bagnold's 1 - (1 - z/H)**1.5."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    s = np.linspace(0, 1, 201)
    ax.plot(1 - (1 - s) ** 1.5, s, "k--", lw=2, label="Bagnold 1-(1-z/H)^1.5")
    for th, sol in vel:
        v = np.asarray(sol.v)
        ax.plot(v / v[-1], np.asarray(sol.z) / H, label=f"{th:g} deg")
    ax.set_xlabel("v/vmax")
    ax.set_ylabel("z/H")
    ax.set_title(f"Velocity profiles, H = {H:g}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
