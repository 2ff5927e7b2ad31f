"""The walk along the fold curve G(x, log H, theta) = (F, dF/dx) = 0 by single shooting:
pseudo-arclength continuation (`_arclength.trace`) of the fold system in the coordinates
v = (x, log H, theta / THETA_SCALE), from a fold at one thickness to another.

Used by `threshold_curve` (the curve itself, its cusps and turning points) and by
`theta_stop` (its last resort at a thin layer where the bracketing search from scratch
fails: at a = 6.61, b = 1, beta = 1.1, alpha0 = 0.005, z0 = 1 the fold's tH falls to 1e-9
by H = 40, the lower end of the root scan, while the walk from H = 5 follows it there).
Every point keeps F_xx, F_logH and F_theta (`watch`): on the stable branch's birth fold
F_xx < 0, F_logH > 0 and F_theta > 0.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._arclength import CurveJet, trace
from ._shooting import H_IN, N_INPUTS, THETA, fold_jacobian

THETA_SCALE = 0.05  # radians per unit of the walk's theta coordinate (about 2.9 degrees)
_FIRST_STEP = 0.05  # arclength steps, in (log tH, log H, theta / THETA_SCALE)
_MAX_STEP = 0.5
_MIN_STEP = 1e-7
_MAX_POINTS = 256
_MAX_TRIES = 600


def _fold_curve_jet(params, options):
    """The fold system's jet in the walk's coordinates v = (x, log H, theta / scale)."""

    def jet_of(v):
        H, theta = jnp.exp(v[1]), THETA_SCALE * v[2]
        e = jnp.eye(N_INPUTS)
        directions = jnp.stack([H * e[H_IN], THETA_SCALE * e[THETA]])
        jet = fold_jacobian(v[0], H, theta, params, options, directions)
        watch = jnp.stack([jet.J[1, 0], jet.J[0, 1], jet.J[0, 2]])  # F_xx, F_logH, F_theta
        return CurveJet(G=jet.G, J=jet.J, ok=jet.ok, watch=watch)

    return jet_of


class Walked(eqx.Module):
    """The single-shooting part of the curve (a fixed-size program output)."""

    v: Float[Array, "p 3"]
    watch: Float[Array, "p 3"]
    n: Array
    reached_end: Array
    below_floor: Array
    failed: Array


def walk(x0, H_start, theta0, H_end, params, options, active=True) -> Walked:
    """The arclength walk from the fold (x0, theta0) at H_start to H_end (see the module
    docstring); nothing is walked where not `active`. No derivatives: apply the implicit
    function theorem at the answer."""
    x0, H_start, theta0, H_end, params = jax.lax.stop_gradient(
        (x0, H_start, theta0, H_end, params)
    )
    v0 = jnp.stack([x0, jnp.log(H_start), theta0 / THETA_SCALE])
    e_H = jnp.eye(3)[1]
    curve = trace(
        _fold_curve_jet(params, options),
        v0,
        e_H,
        _FIRST_STEP,
        _MAX_STEP,
        _MIN_STEP,
        e_H,
        jnp.log(H_end),
        jnp.log(H_start) - jnp.log(2.0),
        _MAX_POINTS,
        _MAX_TRIES,
        active,
    )
    return Walked(
        v=curve.u,
        watch=curve.watch,
        n=curve.n,
        reached_end=curve.reached_end,
        below_floor=curve.below_floor,
        failed=curve.failed,
    )


def is_birth(watch):
    """Whether each watched point (rows of F_xx, F_logH, F_theta) is a birth fold."""
    return (watch[..., 0] < 0) & (watch[..., 1] > 0) & (watch[..., 2] > 0)
