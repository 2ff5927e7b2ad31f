"""Numerical options: static configuration of the solvers (changing them recompiles)."""

import diffrax as dfx
import equinox as eqx


class Options(eqx.Module):
    """How jaxchute integrates and solves. All fields are static.

    **Arguments:**

    - `solver`: the diffrax solver for the shooting ODEs. Default `diffrax.Tsit5()`.
    - `rtol`, `atol`: tolerances of the adaptive step-size controller. The temperature
      variables are scaled by their top value, so `atol` is relative to it.
    - `max_steps`: bound on integrator steps; exhaustion is reported as
      `RESULTS.integration_failed`, never a hang.
    - `n_scan`: number of log-spaced trial top temperatures in the root scan.
    - `tH_min`, `tH_max`: range of the scan of the top temperature t(H).
    - `newton_iters`: maximum safeguarded-Newton iterations per bracketed root.
    - `n_cells`: cells of the finite-volume grid of the linear stability computation.
    """

    solver: dfx.AbstractSolver = eqx.field(static=True, default_factory=dfx.Tsit5)
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-12)
    max_steps: int = eqx.field(static=True, default=8192)
    n_scan: int = eqx.field(static=True, default=144)
    tH_min: float = eqx.field(static=True, default=1e-10)
    tH_max: float = eqx.field(static=True, default=1e3)
    newton_iters: int = eqx.field(static=True, default=60)
    n_cells: int = eqx.field(static=True, default=128)
