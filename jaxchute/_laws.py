"""Published empirical laws of glass beads on a rough incline, in grain diameters: what the
model's figures are compared with.

These are fits to measurements, not measurements: Pouliquen & Forterre (2002) and
Forterre & Pouliquen (2003) give H_stop(theta) for glass beads of d = 0.5 mm (the 2002
paper's grain size is assumed to be the same), and Pouliquen (1999) the flow rule
u/sqrt(g H) = beta_P H/H_stop(theta). `fits/make_datasets.py` samples the shipped datasets
from the same functions.
"""

import numpy as np

FLOW_RULE_BETA = 0.136  # Pouliquen, Phys. Fluids 11, 542 (1999), glass beads


def hstop_forterre_pouliquen_2003(theta_deg):
    """h_stop = L (tan z2 - tan theta)/(tan theta - tan z1), z1 = 20.9 deg, z2 = 32.76 deg,
    L = 0.825 mm = 1.65 d (J. Fluid Mech. 486, 21, 2003). Infinite at or below z1."""
    t = np.tan(np.deg2rad(np.asarray(theta_deg, dtype=float)))
    t1, t2 = np.tan(np.deg2rad(20.9)), np.tan(np.deg2rad(32.76))
    with np.errstate(divide="ignore"):
        return np.where(t > t1, 1.65 * (t2 - t) / (t - t1), np.inf)


def hstop_pouliquen_forterre_2002(theta_deg):
    """tan theta_stop(h) = tan d1 + (tan d2 - tan d1)/(1 + h/L), d1 = 21 deg, d2 = 30.7 deg,
    L = 0.65 mm = 1.3 d (J. Fluid Mech. 453, 133, 2002), solved for h. Infinite at or below
    d1; zero at or above d2."""
    t = np.tan(np.deg2rad(np.asarray(theta_deg, dtype=float)))
    t1, t2 = np.tan(np.deg2rad(21.0)), np.tan(np.deg2rad(30.7))
    with np.errstate(divide="ignore"):
        h = 1.3 * ((t2 - t1) / (t - t1) - 1.0)
    return np.where(t > t1, np.maximum(h, 0.0), np.inf)


def theta_stop_pouliquen_forterre_2002(H):
    """The same law as a function of the thickness H (grain diameters), in degrees."""
    t1, t2 = np.tan(np.deg2rad(21.0)), np.tan(np.deg2rad(30.7))
    return np.rad2deg(np.arctan(t1 + (t2 - t1) / (1.0 + np.asarray(H, dtype=float) / 1.3)))


HSTOP_LAWS = {
    "Forterre & Pouliquen 2003 (glass)": hstop_forterre_pouliquen_2003,
    "Pouliquen & Forterre 2002 (glass)": hstop_pouliquen_forterre_2002,
}
