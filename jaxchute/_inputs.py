"""Validation of the physical inputs: eager errors outside jit, a traced mask inside."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._config import as_float64, check_float64, is_concrete
from ._params import Params, params_valid


def check_range(label, value, ok, allowed):
    """Raise `ValueError` naming `label` (e.g. "Argument `H`", or a CLI flag) and the first
    bad entry of a concrete `value`; traced values pass (their status reports them)."""
    if is_concrete(value):
        v = np.asarray(value, dtype=float)
        bad = ~(np.isfinite(v) & ok(v))
        if np.any(bad):
            raise ValueError(
                f"{label} = {float(v[bad].ravel()[0])!r} is out of range: need {allowed}"
            )


def check_H(H, label="Argument `H`"):
    check_range(label, H, lambda v: v > 0, "H > 0 (grain diameters), finite")


def check_theta(theta_deg, label="Argument `theta_deg`"):
    check_range(label, theta_deg, lambda v: (v > 0) & (v < 90), "0 < theta < 90 deg, finite")


def check_scalar(value, label, batch):
    """Raise `ValueError` where a one-point function is given an array: its shape is known
    even when traced (under `jax.vmap` each lane is a scalar), and an array would otherwise
    fail deep inside the solver with a broadcasting error. `batch` says what maps a batch."""
    shape = jnp.shape(value)
    if shape != ():
        raise ValueError(f"{label} must be a scalar, got shape {shape}: for a batch use {batch}")


def refuse_traced(where: str, instead: str, *trees):
    """Raise `TypeError` where a host-level driver (it runs its own compiled chunks or
    walk, and reads their answers in Python) is called on traced values, under the user's
    `jax.jit`, `jax.vmap` or `jax.grad`: one line naming it and `instead`, what to use
    there, before anything is traced (it failed inside with JAX's conversion error)."""
    if any(not is_concrete(x) for x in jax.tree_util.tree_leaves(trees)):
        raise TypeError(
            f"{where} runs outside jax.jit, jax.vmap and jax.grad (it drives compiled "
            f"programs from Python and reads their answers): {instead}"
        )


def check_params(params):
    if not isinstance(params, Params):
        raise TypeError(f"Argument `params` must be a jaxchute.Params, got {type(params)}")


def prepare_params(params):
    """float64 check, type check, and array leaves (see `prepare`)."""
    check_float64()
    check_params(params)
    return jax.tree_util.tree_map(lambda x: as_float64(x), params)


def prepare(H, theta_deg, params, point=None):
    """Eager checks and conversion to float64 arrays (traced values pass through); for the
    one-point function named `point` H and theta_deg must be scalars.

    Returns (H, theta_deg, params); params leaves are made arrays too, since a Python float
    put in by `eqx.tree_at` would otherwise be static under jit and recompile per value.
    """
    params = prepare_params(params)
    H = as_float64(H)
    theta_deg = as_float64(theta_deg)
    if point is not None:
        batch = f"`phase_diagram`, or `jax.vmap` of `{point}`"
        check_scalar(H, "Argument `H`", batch)
        check_scalar(theta_deg, "Argument `theta_deg`", batch)
    check_H(H)
    check_theta(theta_deg)
    return H, theta_deg, params


def inputs_valid(H, theta_deg, params):
    ok_H = jnp.isfinite(H) & (H > 0)
    ok_theta = jnp.isfinite(theta_deg) & (theta_deg > 0) & (theta_deg < 90)
    return ok_H & ok_theta & params_valid(params)


def safe_inputs(valid, H, theta_deg, params):
    """(H, theta_deg, params) with an invalid lane's values replaced by harmless ones (the
    paper's parameters, H = 20, 45 deg). The solvers run on every lane of a batch in
    lock-step; on NaN or out-of-range inputs their loops would run to their iteration
    limits and hold the whole batch back. The lane's result is masked by its
    `invalid_input` status anyway."""
    default = Params(momentum=params.momentum)
    H = jnp.where(valid, H, 20.0)
    theta_deg = jnp.where(valid, theta_deg, 45.0)
    params = jax.tree_util.tree_map(
        lambda x, d: jnp.where(valid, x, d), params, eqx.filter(default, eqx.is_array)
    )
    return H, theta_deg, params
