"""The one enumeration of statuses carried by every public result."""

import equinox as eqx


class RESULTS(eqx.Enumeration):
    """Status of a jaxchute computation.

    Compare with `==`, e.g. `sol.result == jc.RESULTS.successful`. Under `jax.vmap` every
    lane carries its own status, so one failed point never poisons the batch.
    """

    successful = "converged"
    jammed = "jammed: no linearly stable flowing state exists at this (H, theta); only t = 0"
    not_converged = (
        "the Newton iteration did not converge; try a finer root scan (`Options.n_scan`) or "
        "looser tolerances"
    )
    integration_failed = (
        "the ODE integration failed or ran out of steps; try increasing `Options.max_steps`"
    )
    ill_conditioned = (
        "single shooting is ill-conditioned at this thickness (the residual is "
        "exponentially sensitive to the top temperature); results are not trustworthy: "
        "lower `Options.H_switch` so that multiple shooting solves it. (From h_stop: the "
        "angle is so close to theta_c that theta_stop(H) is flatter than its own accuracy "
        "can resolve to 1e-9 in H; the H_stop given is one thickness of that range. From a "
        "thin layer's threshold: the residual barely changes with H or theta at the fold, "
        "so that its estimated error exceeds half of 1e-9; the value is kept.)"
    )
    too_many_roots = (
        "more steady states than `max_roots`: only the largest `max_roots` are reported "
        "(among them the stable state, if any); pass a larger `max_roots` for all of them"
    )
    beyond_range = (
        "no linearly stable flowing state for any H <= Options.H_max: H_stop is infinite "
        "(theta at or below the thick-layer limit theta_c) or beyond Options.H_max"
    )
    threshold_elsewhere = (
        "below part of the walked fold curve a stable state of another branch exists: "
        "there theta_stop(H) lies on another fold curve, which the walk does not reach; "
        "see the curve's `threshold` flags (`theta_stop` solves those thicknesses alone)"
    )
    fold_curve_turns = (
        "the stable branch's fold curve has a cusp or a turning point (or turns back to "
        "thinner layers) within the range walked: theta_stop(H) is not single-valued there; "
        "see the curve's `cusp`, `theta_turn` and `H_turn` flags"
    )
    invalid_input = (
        "invalid input: theta outside (0, 90) deg, H <= 0, NaN, or a parameter out of range"
    )


def messages(result) -> list[str]:
    """The readable message of every entry of a (possibly batched) `RESULTS` value."""
    import numpy as np

    table = RESULTS._index_to_message
    return [table[int(i)] for i in np.asarray(result._value).ravel()]


def names(result) -> list[str]:
    """The name of every entry of a (possibly batched) `RESULTS` value ("successful",
    "jammed", ...): what JSON outputs and tables print."""
    import numpy as np

    table = {item._value.item(): name for name, item in RESULTS._name_to_item.items()}
    return [table[int(i)] for i in np.asarray(result._value).ravel()]


def raise_if_failed(result, failed: tuple, where: str):
    """Raise `RuntimeError` when any entry of `result` is one of the statuses `failed`.

    Called on concrete results, outside jit: programs then hold no host callback, so JAX's
    persistent compilation cache can store them. Inside a user's own `jax.jit` (a traced
    result) the check falls back to `equinox`'s runtime error, which does compile one.
    """
    import jax
    import numpy as np

    value = result._value
    if isinstance(value, jax.core.Tracer):
        mask = False
        for status in failed:
            mask = mask | (result == status)
        return result.error_if(result, mask)
    codes = np.asarray(value)
    hit = np.isin(codes, [s._value for s in failed])
    if hit.any():
        message = RESULTS._index_to_message[int(codes[hit].ravel()[0])]
        raise RuntimeError(f"{where}: {message} (pass throw=False to get the status instead)")
    return result
