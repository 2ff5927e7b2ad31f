"""The bulk bound theta_inf: no layer of any thickness flows below it (docs/model.md).

Far below the top (p >> p0) and without conduction, heating balances dissipation locally when
(a/b) tan(theta)^2 h(alpha) = 1, h(alpha) = (1 - alpha)/(alpha g(alpha)). Net heat production
over a layer must vanish, so some depth must heat at least as much as it dissipates, which is
impossible when tan(theta)^2 < b/(a max h).
"""

import jax
import jax.numpy as jnp

from ._model import bulk_heating_ratio


def max_bulk_heating_ratio(params):
    """max over alpha in (0, 1) of h(alpha); differentiable (envelope theorem: the maximiser
    is found under stop_gradient and h is evaluated there)."""
    u = jnp.linspace(-40.0, -1e-6, 4001)  # u = log alpha
    sp = jax.lax.stop_gradient(params)
    h = lambda u_: bulk_heating_ratio(jnp.exp(u_), sp)  # noqa: E731
    u0 = u[jnp.argmax(h(u))]
    d1 = jax.grad(h)
    d2 = jax.grad(d1)

    def newton(_, u_):
        step = d1(u_) / d2(u_)
        ok = jnp.isfinite(step) & (d2(u_) < 0)
        return jnp.clip(jnp.where(ok, u_ - step, u_), -40.0, -1e-9)

    u_star = jax.lax.fori_loop(0, 30, newton, u0)
    return bulk_heating_ratio(jnp.exp(jax.lax.stop_gradient(u_star)), params)


def theta_inf_rad(params):
    return jnp.arctan(jnp.sqrt(params.b / (params.a * max_bulk_heating_ratio(params))))
