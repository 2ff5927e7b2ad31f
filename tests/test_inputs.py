"""Bad input: eager ValueErrors naming the value outside jit, an error status inside jit."""

import jax
import jax.numpy as jnp
import pytest

import jaxchute as jc
from jaxchute import _states, _threshold


@pytest.mark.parametrize(
    "H,theta,match",
    [
        (40.0, 0.0, "theta_deg"),
        (40.0, 90.0, "theta_deg"),
        (40.0, -5.0, "theta_deg"),
        (40.0, float("nan"), "theta_deg"),
        (0.0, 22.0, "`H` = 0.0"),
        (-3.0, 22.0, "`H` = -3.0"),
        (float("nan"), 22.0, "`H`"),
    ],
)
def test_bad_H_theta_raise(H, theta, match):
    with pytest.raises(ValueError, match=match):
        jc.solve(H, theta)
    with pytest.raises(ValueError, match=match):
        jc.flowing_states(H, theta)


@pytest.mark.parametrize(
    "field,value",
    [
        ("a", 0.0),
        ("a", -1.0),
        ("b", -0.1),
        ("z0", 0.0),
        ("alpha0", 0.0),
        ("alpha0", 1.0),
        ("beta", 0.9),
        ("k", 0.0),
        ("a", float("nan")),
    ],
)
def test_bad_params_raise(field, value):
    with pytest.raises(ValueError, match=f"Params.{field}"):
        jc.Params(**{field: value})


def test_bad_momentum_option():
    with pytest.raises(ValueError, match="momentum"):
        jc.Params(momentum="paper")


def test_float32_is_refused():
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(ValueError, match="float64"):
            jc.solve(40.0, 22.0)
    finally:
        jax.config.update("jax_enable_x64", True)


# Under the user's jit and vmap, bad lanes get `invalid_input` and poison nothing: checked
# in test_states.py, for `profiles` (CI) and `solve` (`-m slow`: one compiled batch for
# this and the no-retrace check).


def test_public_signatures_are_checked_at_run_time():
    """The tests run the public API under jaxtyping's runtime checks (`conftest.py`): a
    thickness of the wrong shape, or a 2-d set of angles, is refused by the annotation
    before anything is computed."""
    import jaxtyping

    with pytest.raises(jaxtyping.TypeCheckError, match="parameter 'H'"):
        jc.solve(jnp.ones(2), 22.0)
    with pytest.raises(jaxtyping.TypeCheckError, match="parameter 'theta_deg'"):
        jc.hstop_curve(jnp.ones((2, 2)))


# the functions as users call them: conftest wraps `jc.*` in jaxtyping's runtime checks,
# which refuse an array by its annotation before the function's own check
_ONE_POINT_CALLS = [
    (lambda: _states.solve(jnp.array([40.0, 41.0]), 22.0), r"`H` must be a scalar.*\(2,\).*solve"),
    (
        lambda: _states.flowing_states(40.0, jnp.ones((2, 1))),
        r"`theta_deg` must be a scalar.*\(2, 1\).*phase_diagram",
    ),
    (lambda: _states.profiles(jnp.array([1.0, 2.0]), 40.0, 22.0), r"`tH` must be a scalar"),
    (lambda: _threshold.h_stop(jnp.array([22.0, 23.0])), r"`theta_deg`.*scalar.*hstop_curve"),
    (lambda: _threshold.theta_stop(jnp.array([5.0, 10.0])), r"`H`.*scalar.*threshold_curve"),
    (lambda: jax.jit(_threshold.h_stop)(jnp.array([22.0, 23.0])), r"`theta_deg` must be a scalar"),
]


@pytest.mark.parametrize("call,match", _ONE_POINT_CALLS)
def test_an_array_given_to_a_one_point_function_is_refused_before_any_computation(call, match):
    """One point per call (batches: phase_diagram, hstop_curve, threshold_curve or vmap):
    an array fails at once with its shape named, also under jit (its shape is known there),
    instead of a broadcasting error from deep inside the solver after tracing it."""
    with pytest.raises(ValueError, match=match):
        call()


# the drivers that place and read compiled programs from Python, called on traced values
_DRIVERS_UNDER_TRANSFORMATIONS = [
    (lambda: jax.jit(lambda h: jc.phase_diagram(h, 22.0).tH)(jnp.array([40.0])), "phase_diagram"),
    (lambda: jax.vmap(lambda h: jc.phase_diagram(h, 22.0).tH)(jnp.ones(2)), "phase_diagram"),
    (
        lambda: jax.grad(lambda a: jc.phase_diagram(40.0, 22.0, jc.Params(a=a)).tH.sum())(1.3),
        "phase_diagram",
    ),
    (
        lambda: jax.grad(lambda a: jc.threshold_curve(jc.Params(a=a)).theta_stop_deg[0])(1.3),
        "threshold_curve",
    ),
    (lambda: jax.jit(lambda t: jc.sensitivity(t).H_stop)(jnp.array([22.0])), "sensitivity"),
]


@pytest.mark.parametrize("call,name", _DRIVERS_UNDER_TRANSFORMATIONS)
def test_a_driver_under_jit_vmap_or_grad_says_so_in_one_line(call, name):
    """`phase_diagram`, `threshold_curve` and `sensitivity` drive their compiled chunks,
    walk or curve from Python; on traced values they failed deep inside with JAX's
    array-conversion error.
    Now: a one-line TypeError naming the function and what to use instead, before
    anything is traced."""
    with pytest.raises(TypeError, match=rf"^{name} runs outside jax.jit.*: (under|for) ") as e:
        call()
    assert "\n" not in str(e.value)


def test_hstop_curve_under_the_users_trace_keeps_its_status_check():
    """`hstop_curve` is meant for the user's jit and vmap (its docstring); with the
    default `throw=True` its check read the traced status with numpy and failed. Traced,
    the check is equinox's runtime error, as for `h_stop` (traced only: nothing compiles)."""
    jaxpr = jax.make_jaxpr(lambda t: jc.hstop_curve(t))(jnp.array([22.0, 23.0]))
    assert "callback" in str(jaxpr)
    quiet = jax.make_jaxpr(lambda t: jc.hstop_curve(t, throw=False))(jnp.array([22.0, 23.0]))
    assert "callback" not in str(quiet)
