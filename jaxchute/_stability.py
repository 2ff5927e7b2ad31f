r"""Linear stability of a steady state of the time-dependent temperature equation.

With time restored, $c\,\phi\,\partial_\tau t = \partial_z[(p+t)t_z/\sqrt t] + a\sigma^2/(g\sqrt t)
- b p\sqrt t$, with $p$ slaved to $t$ through eq. (1a) and $p(H) = p_0$ at every instant
(so a perturbation of $t$ changes $p$ non-locally, everywhere below it). The operator is
discretised by finite volumes on a uniform grid (zero flux through both boundaries), $p$ is
integrated from the top by RK4 on the same grid, and the Jacobian comes from forward-mode
autodiff. A state is stable when every eigenvalue of $\mathrm{diag}(\phi)^{-1} J$ has negative
real part; `c > 0` only rescales time, so the spectrum is reported for c = 1. The largest
real part comes from matrix products (`_spectral_abscissa`), not from a non-symmetric
eigensolver, so that the check runs on accelerators too.
"""

import jax
import jax.numpy as jnp
import numpy as np

from ._model import density, inv_g_over_w, pressure_slope, shear_stress, top_pressure
from ._options import Options
from ._shooting import trajectory
from ._spectral_abscissa import spectral_abscissa


def cell_zetas(n):
    """zeta = 1 - z/H of the cell centres, ascending (from the top down): numpy constants."""
    return 1.0 - (np.arange(n)[::-1] + 0.5) / n


def energy_residual(t, H, theta, params):
    """Discrete right-hand side of the energy equation at the cell centres, and phi there."""
    n = t.shape[0]
    h = H / n
    t_top = 1.5 * t[-1] - 0.5 * t[-2]  # extrapolated: t(H) is free in the dynamics

    def dp(p, tt):
        return pressure_slope(p, tt, theta, params)

    def rk4_down(p, t_up, t_down, dz):
        # integrate dp/dz downwards over dz, t linear between the two ends
        t_mid = 0.5 * (t_up + t_down)
        k1 = dp(p, t_up)
        k2 = dp(p - 0.5 * dz * k1, t_mid)
        k3 = dp(p - 0.5 * dz * k2, t_mid)
        k4 = dp(p - dz * k3, t_down)
        return p - dz * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0

    p_first = rk4_down(top_pressure(theta, params), t_top, t[-1], 0.5 * h)

    def step(p, pair):
        t_up, t_down = pair
        p_new = rk4_down(p, t_up, t_down, h)
        return p_new, p_new

    _, p_rest = jax.lax.scan(step, p_first, (t[:0:-1], t[-2::-1]))
    p = jnp.concatenate([p_rest[::-1], p_first[None]])

    w = jnp.sqrt(t)
    conductivity = (p + t) / w
    face = 0.5 * (conductivity[1:] + conductivity[:-1])
    flux = jnp.concatenate([jnp.zeros(1), face * (t[1:] - t[:-1]) / h, jnp.zeros(1)])
    sigma = shear_stress(p, theta, params)
    heating = params.a * sigma**2 * inv_g_over_w(p, w, params) * w
    dissipation = params.b * p * w
    return (flux[1:] - flux[:-1]) / h + heating - dissipation, density(p, t)


def steady_temperature_on_cells(x, H, theta, params, options: Options):
    """t at the cell centres of the steady state with log t(H) = x."""
    y = trajectory(x, H, theta, params, options, cell_zetas(options.n_cells))
    w = y[::-1, 1] * jnp.exp(0.5 * x)
    return w * w


def stability_matrix_on_cells(t, H, theta, params, weight: str = "phi"):
    """diag(weight)^{-1} dE/dt at the steady temperature t on the cell centres."""
    t = jax.lax.stop_gradient(t)
    J = jax.jacfwd(lambda tt: energy_residual(tt, H, theta, params)[0])(t)
    phi = energy_residual(t, H, theta, params)[1]
    if weight == "phi":
        return J / phi[:, None]
    if weight == "one":
        return J
    raise ValueError(f"weight must be 'phi' or 'one', got {weight!r}")


def leading_eigenvalue(
    x, H, theta, params, options: Options, weight: str = "phi", sign_only: bool = False
):
    """Largest real part of the spectrum of the linearised temperature dynamics."""
    t = steady_temperature_on_cells(x, H, theta, params, options)
    return leading_eigenvalue_on_cells(t, H, theta, params, weight, sign_only)


def leading_eigenvalue_on_cells(t, H, theta, params, weight: str = "phi", sign_only: bool = False):
    """Largest real part of the spectrum, from the steady temperature on the cell centres
    (from single or multiple shooting). With `sign_only` (static), only its sign: for the
    callers that ask "stable?" alone, at about half the cost (`_spectral_abscissa`)."""
    M = stability_matrix_on_cells(t, H, theta, params, weight)
    return spectral_abscissa(M, sign_only=sign_only).value


def leading_eigenvalue_is_below(t, H, theta, params, bound):
    """Whether every eigenvalue's real part lies below `bound`, from the steady temperature
    on the cell centres: the sign of the spectral abscissa of M - bound I (`sign_only`,
    so the squarings stop once it is certain)."""
    M = stability_matrix_on_cells(t, H, theta, params)
    shifted = M - bound * jnp.eye(M.shape[0], dtype=M.dtype)
    return spectral_abscissa(shifted, sign_only=True).value < 0
