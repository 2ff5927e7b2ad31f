"""Sensitivity of the jamming threshold: dH_stop/dparam and elasticities along a curve."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _programs as programs
from ._config import as_float64
from ._folds import implicit_fold
from ._inputs import check_theta, prepare_params, refuse_traced
from ._options import Options
from ._params import Params
from ._results import RESULTS
from ._threshold import hstop_curve
from ._typing import Angles

PARAMETERS = ("a", "b", "beta", "alpha0", "z0")


class Sensitivity(eqx.Module):
    """Derivatives of H_stop along a curve of angles.

    - `derivative[name]`: dH_stop/dparam (grain diameters per unit of the parameter);
      `derivative["theta_deg"]`: dH_stop/dtheta per degree.
    - `elasticity[name]`: (param/H_stop) dH_stop/dparam, the relative change of H_stop per
      relative change of the parameter (dimensionless, comparable across parameters).
    NaN where H_stop is not finite (at and below theta_inf, or `result` not successful).
    """

    theta_deg: Float[Array, " n"]
    H_stop: Float[Array, " n"]
    derivative: dict
    elasticity: dict
    result: RESULTS


def _derivatives(u, theta, params, options):
    def one(u, th):
        def H_of(th, p):
            return jnp.exp(implicit_fold(u, th, p, options, "H")[1])

        return jax.jacfwd(H_of, argnums=(0, 1))(th, params)

    d_theta, d_params = jax.vmap(one)(u, theta)
    return d_theta, d_params


_derivatives_jit = eqx.filter_jit(_derivatives)


def sensitivity(
    theta_deg: Angles, params: Params = Params(), *, options: Options = Options()
) -> Sensitivity:
    """dH_stop/dparam and elasticities at each angle of `theta_deg` (1-d array, degrees),
    for every model parameter that H_stop depends on (a, b, beta, alpha0, z0; not k), and
    dH_stop/dtheta. H_stop comes from `hstop_curve`; the derivatives from the implicit
    function theorem on the fold system at each point (exact, not finite differences).
    Returns a `Sensitivity`. Under `jax.jit`, `jax.vmap` or `jax.grad` it raises `TypeError`
    (it reads the curve's statuses in Python): there take `jax.grad` of `jaxchute.h_stop`."""
    refuse_traced("sensitivity", "under them take jax.grad of jaxchute.h_stop", theta_deg, params)
    params = prepare_params(params)
    theta_deg = as_float64(theta_deg)
    if theta_deg.ndim != 1:
        raise ValueError(f"Argument `theta_deg` must be a 1-d array, got shape {theta_deg.shape}")
    check_theta(theta_deg)
    curve = hstop_curve(theta_deg, params, options=options, full_output=True, throw=False)
    ok = np.asarray(curve.result._value == RESULTS.successful._value) & np.isfinite(
        np.asarray(curve.H_stop)
    )
    H = np.where(ok, np.asarray(curve.H_stop), 1.0)
    tH = np.where(ok, np.asarray(curve.tH), 1.0)
    u = jnp.stack([jnp.log(tH), jnp.log(H)], axis=-1)
    args = (jnp.asarray(u), jnp.deg2rad(theta_deg), params)
    d_theta, d_params = programs.run(
        "sensitivity", _derivatives, _derivatives_jit, args, (options,)
    )
    nan = np.full(theta_deg.shape, np.nan)
    derivative = {"theta_deg": np.where(ok, np.deg2rad(1.0) * np.asarray(d_theta), nan)}
    elasticity = {}
    for name in PARAMETERS:
        d = np.where(ok, np.asarray(getattr(d_params, name)), nan)
        derivative[name] = d
        elasticity[name] = float(getattr(params, name)) * d / np.where(ok, H, np.nan)
    return Sensitivity(
        theta_deg=theta_deg,
        H_stop=curve.H_stop,
        derivative=derivative,
        elasticity=elasticity,
        result=curve.result,
    )
