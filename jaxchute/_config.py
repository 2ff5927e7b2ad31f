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
