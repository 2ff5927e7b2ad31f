"""Checks on the JAX configuration that every public entry point makes."""

import jax


def check_float64() -> None:
    """jaxchute's tolerances (1e-10 and tighter) need float64; refuse to run without it."""
    if not jax.config.read("jax_enable_x64"):
        raise ValueError(
            "jaxchute needs float64, but `jax_enable_x64` is False. Run "
            "`jax.config.update('jax_enable_x64', True)` (or set the environment variable "
            "JAX_ENABLE_X64=1) before calling jaxchute. Float32 is refused: the shooting "
            "residual loses all accuracy at the tolerances this model needs."
        )


def is_concrete(x) -> bool:
    """True when `x` holds a value now (not a tracer inside jit/vmap/grad)."""
    return not isinstance(x, jax.core.Tracer)


def as_float64(x):
    """`x` as a float64 JAX array. Python and numpy values are put on the device as they
    are: `jnp.asarray` would compile a small conversion program for them, which JAX does not
    keep in its persistent cache, so that every process would pay it again."""
    import jax.numpy as jnp
    import numpy as np

    if isinstance(x, jax.Array | jax.core.Tracer):
        return jnp.asarray(x, dtype=float)
    return jax.device_put(np.asarray(x, dtype=np.float64))
