"""The jamming threshold against the independent oracle's fold (`oracle.py`, from scratch)
and the bulk bound."""

from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest

import jaxchute as jc
from jaxchute._folds import _fold_newton
from jaxchute._inputs import prepare_params

ANGLES = (20.6, 21.0, 22.0, 25.0, 30.0)


@pytest.fixture(scope="session")
def thresholds(paper):
    return {th: jc.h_stop(th, paper, full_output=True) for th in ANGLES}


def test_h_stop_matches_the_oracle_from_scratch(thresholds):
    for th, r in thresholds.items():
        assert r.result == jc.RESULTS.successful
        tH_ref, H_ref = oracle.h_stop(np.deg2rad(th))
        # the fold solve's tolerance is 1e-10 (a Newton step below it)
        np.testing.assert_allclose(float(r.H_stop), H_ref, rtol=1e-9, err_msg=str(th))
        # F is quadratic in tH at a fold: an error e in F moves the maximiser by ~sqrt(e),
        # so the oracle's tH is good to ~1e-6 only
        np.testing.assert_allclose(float(r.tH), tH_ref, rtol=1e-5, err_msg=str(th))


def test_paper_sanity_value(thresholds):
    """A coarse sanity value: H_stop(22 deg) lies between 10 and 11 (a fold solve that lands
    near 36 has found a small-tH branch)."""
    assert 10.0 < float(thresholds[22.0].H_stop) < 11.0


def test_residual_and_slope_vanish_at_the_fold(thresholds):
    for th, r in thresholds.items():
        tH, H = float(r.tH), float(r.H_stop)
        f = lambda x: oracle.residual(x, H, np.deg2rad(th), rtol=1e-13)  # noqa: E731
        scale = abs(f(0.5 * tH))
        assert abs(f(tH)) < 1e-6 * scale
        h = 1e-4 * tH
        assert abs((f(tH + h) - f(tH - h)) / (2 * h)) * tH < 1e-3 * scale


@pytest.mark.parametrize("th", [22.0, 25.0])
def test_stable_state_born_at_the_fold(th, thresholds):
    """No positive root of any kind just below H_stop; a stable state just above."""
    H = float(thresholds[th].H_stop)
    assert len(oracle.roots(0.995 * H, np.deg2rad(th), n=300)) == 0
    above = jc.flowing_states(1.005 * H, th)
    assert int(jnp.sum(above.stable)) == 1


def test_h_stop_decreases_with_theta_and_is_inf_below_theta_inf(thresholds, paper):
    H = [float(thresholds[th].H_stop) for th in ANGLES]
    assert all(a > b for a, b in zip(H, H[1:]))
    below = jc.h_stop(19.0, paper, full_output=True)
    assert np.isinf(float(below.H_stop))
    assert below.result == jc.RESULTS.jammed


def test_theta_inf_matches_the_oracle(paper):
    deg = np.rad2deg(oracle.theta_inf())
    np.testing.assert_allclose(float(jc.theta_inf(paper)), deg, rtol=1e-12)
    par = dict(oracle.PAPER, beta=1.75, alpha0=0.01)
    np.testing.assert_allclose(
        float(jc.theta_inf(jc.Params(beta=1.75, alpha0=0.01))),
        np.rad2deg(oracle.theta_inf(par)),
        rtol=1e-12,
    )
    # beta = 1 (Enskog-like): h = 1 - alpha, max 1, tan^2 theta_inf = b/a
    np.testing.assert_allclose(
        float(jc.theta_inf(jc.Params(beta=1.0))), np.rad2deg(np.arctan(np.sqrt(0.111 / 1.3)))
    )


def _fd(f, x0, rel=1e-4):
    h = rel * abs(x0)
    return (f(x0 + h) - f(x0 - h)) / (2 * h)


def test_theta_inf_gradient(paper):
    g = jax.grad(jc.theta_inf)(paper)
    for name in ("a", "b", "beta", "alpha0"):
        fd = _fd(
            lambda x: float(jc.theta_inf(eqx.tree_at(lambda p: getattr(p, name), paper, x))),
            float(getattr(paper, name)),
        )
        np.testing.assert_allclose(float(getattr(g, name)), fd, rtol=1e-6, err_msg=name)


_newton = eqx.filter_jit(_fold_newton)


def _by_newton(mode, out):
    """h_stop (mode "H") or theta_stop ("theta") at perturbed arguments by plain Newton on
    the fold system started from the unperturbed fold `out`: neither the bracketing search
    nor the implicit-function-theorem derivative is involved."""
    y = jnp.log(out.H_stop) if mode == "H" else jnp.deg2rad(out.theta_stop_deg)
    u0 = jnp.stack([jnp.log(out.tH), y])

    def f(x, p):
        fixed = jnp.deg2rad(x) if mode == "H" else jnp.asarray(x, dtype=float)
        u, converged, _ = _newton(u0, fixed, prepare_params(p), jc.Options(), mode)
        assert bool(converged)
        return float(jnp.exp(u[1]) if mode == "H" else jnp.rad2deg(u[1]))

    return f


def _check_gradients(fn, x0, paper, value, rel=1e-4, rtol=1e-5):
    """jax.grad of fn(x, params) w.r.t. x and each parameter against central differences
    of value(x, params), steps `rel` relative, to `rtol`; the gradient (w.r.t. x, params)."""
    g_x, g_p = jax.grad(fn, argnums=(0, 1))(x0, paper)
    fd_x = _fd(lambda x: value(x, paper), x0, rel)
    np.testing.assert_allclose(float(g_x), fd_x, rtol=rtol)
    for name in ("a", "b", "beta", "alpha0", "z0"):
        fd = _fd(
            lambda x: value(x0, eqx.tree_at(lambda p: getattr(p, name), paper, x)),
            float(getattr(paper, name)),
            rel,
        )
        np.testing.assert_allclose(float(getattr(g_p, name)), fd, rtol=rtol, err_msg=name)
    return g_x, g_p


def test_h_stop_gradients_match_finite_differences(thresholds, paper):
    value = _by_newton("H", thresholds[22.0])
    assert float(_check_gradients(lambda th, p: jc.h_stop(th, p), 22.0, paper, value)[0]) < 0


def test_theta_stop_inverts_h_stop_and_its_gradients(thresholds, paper):
    for th in (21.0, 25.0):
        H = thresholds[th].H_stop
        np.testing.assert_allclose(float(jc.theta_stop(H, paper)), th, rtol=0, atol=1e-8)
    # the public jax.grad: the value's program, then the implicit function theorem at its
    # fold (the program `theta_stop-tangent`), against plain Newton at perturbed arguments
    out = jc.theta_stop(15.0, paper, full_output=True)
    value = _by_newton("theta", out)
    g_H, _ = _check_gradients(lambda H, p: jc.theta_stop(H, p), 15.0, paper, value)
    assert float(g_H) < 0


def test_curve_equals_pointwise(thresholds, paper, monkeypatch):
    """`hstop_curve` (the continuation along its angles) equals `h_stop` from scratch at
    each angle; below theta_inf (19.79 deg) it is `jammed`, between theta_inf and theta_c
    (20.001) `beyond_range`, both infinite. An angle whose answer lies beyond fold_H_switch
    (20.1 deg, H_stop 60.36) is not single shooting's to give: it is `h_stop`'s (here a
    stand-in, which records the call; the real one, its thick program, in the slow test
    below)."""
    from jaxchute import _threshold

    asked = []

    def stand_in(theta_deg, *args, **kwargs):
        asked.append(theta_deg)
        return _threshold.Threshold(
            jnp.asarray(60.0), jnp.asarray(theta_deg), jnp.asarray(0.65), jc.RESULTS.successful
        )

    monkeypatch.setattr(_threshold, "h_stop", stand_in)
    # two calls of four angles: the program of the other tests' four-angle curves (one
    # compilation of about 20 s for all, where six angles would be a program of their own)
    curve = jc.hstop_curve([30.0, 22.0, 21.0, 20.1], paper, full_output=True, throw=False)
    for i, th in enumerate((30.0, 22.0, 21.0)):
        np.testing.assert_allclose(float(curve.H_stop[i]), float(thresholds[th].H_stop), rtol=1e-9)
    assert asked == [20.1] and float(curve.H_stop[3]) == 60.0
    assert jc.result_names(curve.result) == ["successful"] * 4
    below = jc.hstop_curve([22.0, 21.0, 19.9, 19.0], paper, full_output=True, throw=False)
    np.testing.assert_allclose(
        np.asarray(below.H_stop[:2]), np.asarray(curve.H_stop[1:3]), rtol=1e-10
    )
    assert jc.result_names(below.result) == ["successful"] * 2 + ["beyond_range", "jammed"]
    assert np.all(np.isinf(np.asarray(below.H_stop[2:]))) and asked == [20.1]


@pytest.mark.slow  # the thick h_stop program
def test_curve_beyond_the_switch_is_the_fold_curves(paper):
    """At 20.1 deg after 21 deg, single shooting's continuation and search found 63.12, a
    fold of another branch (theta_stop(63.12) = 20.084 deg), with `successful`: the angle is
    now `h_stop`'s, 60.359, where theta_stop is the angle."""
    curve = jc.hstop_curve(np.array([21.0, 20.1]), paper, full_output=True)
    H = float(curve.H_stop[1])
    np.testing.assert_allclose(H, float(jc.h_stop(20.1, paper)), rtol=1e-12)
    np.testing.assert_allclose(H, 60.359, rtol=1e-4)
    np.testing.assert_allclose(float(jc.theta_stop(H, paper)), 20.1, rtol=0, atol=1e-10)


@pytest.mark.slow  # the thick h_stop and theta_stop programs, and their tangents' (~40 s)
def test_thick_threshold_gradients_match_central_differences(paper):
    """Beyond fold_H_switch the derivatives are the implicit function theorem at the
    multiple-shooting fold (the fold curve's for h_stop, the chain's for theta_stop):
    against central differences of concrete calls, and against each other, as theta_stop
    inverts h_stop. Steps 1e-6 relative (H_stop(theta) is steep 0.1 deg above theta_c:
    steps of 1e-5 leave 4e-7 of truncation in d/dtheta). Measured at 8a61b76: every
    derivative within 8e-9 of its central difference (4e-9 to 8e-9 at steps of 1e-7, where
    rounding takes over), hence 1e-7."""

    def h_stop(th, p):
        return float(jc.h_stop(th, p))

    def theta_stop(H, p):
        return float(jc.theta_stop(H, p))

    dH_dth, dH_dp = _check_gradients(jc.h_stop, 20.1, paper, h_stop, rel=1e-6, rtol=1e-7)
    H = h_stop(20.1, paper)  # 60.36: a thick layer
    dth_dH, dth_dp = _check_gradients(jc.theta_stop, H, paper, theta_stop, rel=1e-6, rtol=1e-7)
    np.testing.assert_allclose(float(dH_dth) * float(dth_dH), 1.0, rtol=1e-9)
    for name in ("a", "b", "beta", "alpha0", "z0"):
        implied = -float(getattr(dth_dp, name)) * float(dH_dth)
        np.testing.assert_allclose(float(getattr(dH_dp, name)), implied, rtol=1e-9)


# slow (30 s in CI: a program of its own for the caller's vmap); in CI the batched
# thresholds are `hstop_curve`'s (above) and `jax.vmap` is test_states.py's (of `solve`)
@pytest.mark.slow
def test_vmap_equals_pointwise(thresholds, paper):
    ths = jnp.array([30.0, 22.0, 21.0, 19.0])
    # H_max = fold_H_switch: single shooting alone, as every H_stop here is below 40 (under
    # vmap the default options compile the thick layers' fold curve too, 2 min)
    thin = jc.Options(H_max=40.0)
    full = jax.vmap(lambda th: jc.h_stop(th, paper, options=thin, full_output=True, throw=False))
    out = full(jnp.append(ths, 20.1))
    batched = out.H_stop
    for i, th in enumerate((30.0, 22.0, 21.0)):
        np.testing.assert_allclose(float(batched[i]), float(thresholds[th].H_stop), rtol=1e-9)
    # 19 deg is below theta_inf (19.79): jammed at every H; H_stop(20.1) = 60.36 (the
    # curve's continuation reaches it) is beyond H_max = 40: `beyond_range`, H_stop = inf
    # (the thick layers' beyond_range, between theta_inf and theta_c: test_fold_curve.py)
    assert jc.result_names(out.result) == ["successful"] * 3 + ["jammed", "beyond_range"]
    assert np.all(np.isinf(np.asarray(batched[3:])))


@pytest.mark.slow  # 9 s of scipy: the benchmark's baseline, not the package
def test_scipy_baseline_h_stop_from_scratch(thresholds):
    """The benchmark's scipy baseline (ascending H sweep, bisection, fold-Newton with
    finite differences; no jaxchute code) finds the same folds: from scratch at 22 deg,
    then by one continuation step at 21 deg."""
    import sys

    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    import scipy_baseline as sb

    tH, H = sb.hstop_curve([21.0, 22.0], rtol=1e-11)
    for i, th in enumerate((21.0, 22.0)):
        np.testing.assert_allclose(H[i], float(thresholds[th].H_stop), rtol=1e-7)
        np.testing.assert_allclose(tH[i], float(thresholds[th].tH), rtol=1e-4)


def test_a_thick_chain_starts_from_the_thin_program_and_its_thinner_tries(monkeypatch):
    """On concrete values a thick theta_stop runs the thin layers' program at
    fold_H_switch, then at layers 4 and 16 times thinner where that fails (the one traced
    program's `_anchor_fold`, here by the host), and the chain from the first that holds.
    Where every try fails, the answer is the one program's: the first try's status at
    every thickness, H_stop = H, no angle. Stand-ins record the calls (nothing compiles)."""
    from jaxchute import _threshold

    asked, chained = [], []

    def stacked(tH, theta_deg, result):  # the thin program's output: three lanes
        one = jc.Threshold(jnp.asarray(jnp.nan), jnp.asarray(theta_deg), jnp.asarray(tH), result)
        return jax.vmap(lambda _: one)(jnp.arange(3))

    def run(name, fn, jitted, args, static):
        assert name == "theta_stop" and static[1] is False  # only the thin program
        asked.append(float(args[0][0]))
        if asked[-1] == 2.5 and succeed:  # the third try holds
            return stacked(0.9, 21.0, jc.RESULTS.successful)
        return stacked(jnp.nan, jnp.nan, jc.RESULTS.not_converged)

    def from_anchor(u_a, H_a, H, params, options):
        chained.append((np.asarray(u_a).tolist(), float(H_a)))
        return "the chain", "its folds"

    monkeypatch.setattr(_threshold.programs, "run", run)
    monkeypatch.setattr(_threshold, "_chain_from_anchor", from_anchor)
    H = jnp.array([100.0, 200.0, 300.0])
    params, options = prepare_params(jc.Params()), jc.Options()
    succeed = True
    out, point = _threshold._run_theta_stop((H, params), (options, True))
    assert (out, point) == ("the chain", ("the chain", "its folds"))
    assert asked == [40.0, 10.0, 2.5]
    np.testing.assert_allclose(chained[0][0], [np.log(0.9), np.deg2rad(21.0)], rtol=1e-15)
    assert chained[0][1] == 2.5
    succeed, asked[:] = False, []
    out, point = _threshold._run_theta_stop((H, params), (options, True))
    assert asked == [40.0, 10.0, 2.5] and len(chained) == 1 and point is None
    assert jc.result_names(out.result) == ["not_converged"] * 3
    np.testing.assert_array_equal(np.asarray(out.H_stop), np.asarray(H))
    assert np.all(np.isnan(np.asarray(out.theta_stop_deg)))
