"""Model parameters as a differentiable pytree."""

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._config import as_float64, is_concrete

# (field, predicate on the value, description of the allowed range)
_RANGES = (
    ("a", lambda v: v > 0, "a > 0"),
    ("b", lambda v: v > 0, "b > 0"),
    ("beta", lambda v: v >= 1, "beta >= 1 (beta > 1 anomalous, beta = 1 Enskog-like)"),
    ("alpha0", lambda v: (v > 0) & (v < 1), "0 < alpha0 < 1"),
    ("z0", lambda v: v > 0, "z0 > 0"),
    ("k", lambda v: v > 0, "k > 0"),
)


def _as_f64(x):
    return as_float64(x)


class Params(eqx.Module):
    """Parameters of the Bocquet-Errami-Lubensky model (reduced units).

    **Arguments:**

    - `a`: viscous heating coefficient, `a = (rho_c d^3)^2/(lambda0 eta0)`. Default 1.3.
    - `b`: collisional dissipation coefficient, `b = eps0 rho_c d^3/lambda0`. Default 0.111.
    - `beta`: exponent of the anomalous viscosity divergence `eta ~ alpha**(-beta)`. Default 1.5.
    - `alpha0`: free volume `1 - rho/rho_c` of the crossover to the anomalous regime. Default 0.05.
    - `z0`: depth (in grain diameters) setting the top pressure `p0 = z0 cos(theta)`. Default 0.5.
    - `k`: velocity scale `rho_c d^3/eta0`; shapes of profiles do not depend on it. Default 1.
    - `momentum`: `"consistent"` (default) uses `dp/dz = -cos(theta) p/(p+t)`, the momentum
      balance; `"printed"` uses the paper's misprinted `-cos(theta) t/(p+t)`, for comparison only.
      A static switch: changing it recompiles.

    Numeric fields are float64 array leaves, so `jax.grad` and `jax.vmap` act on them.
    Concrete out-of-range values raise `ValueError`; traced values are checked inside the
    solvers and reported through the result's status.
    """

    a: Float[Array, ""] = eqx.field(default=1.3, converter=_as_f64)
    b: Float[Array, ""] = eqx.field(default=0.111, converter=_as_f64)
    beta: Float[Array, ""] = eqx.field(default=1.5, converter=_as_f64)
    alpha0: Float[Array, ""] = eqx.field(default=0.05, converter=_as_f64)
    z0: Float[Array, ""] = eqx.field(default=0.5, converter=_as_f64)
    k: Float[Array, ""] = eqx.field(default=1.0, converter=_as_f64)
    momentum: Literal["consistent", "printed"] = eqx.field(default="consistent", static=True)

    def __check_init__(self):
        if self.momentum not in ("consistent", "printed"):
            raise ValueError(
                f"Params.momentum must be 'consistent' or 'printed', got {self.momentum!r}"
            )
        for name, ok, allowed in _RANGES:
            value = getattr(self, name)
            if is_concrete(value):
                v = np.asarray(value)
                if not np.all(np.isfinite(v) & ok(v)):
                    raise ValueError(f"Params.{name} = {v} is out of range: need {allowed}")


def params_valid(params: Params):
    """Traced check of the ranges, for use inside jit (status instead of an exception)."""
    ok = jnp.asarray(True)
    for name, pred, _ in _RANGES:
        v = getattr(params, name)
        ok = ok & jnp.all(jnp.isfinite(v) & pred(v))
    return ok
