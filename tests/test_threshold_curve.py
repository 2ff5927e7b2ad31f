"""The threshold as one curve (`threshold_curve`): pseudo-arclength continuation of the fold
system. The walk is checked on analytic curves with known cusps and turning points, then
at the paper's parameters against the independent oracle's thresholds from scratch and
against `h_stop` / `theta_stop` / `hstop_curve` (and `theta_c`: in `test_thick_layers.py`,
where its program is compiled), and at a parameter set whose threshold curve
has a swallowtail (two cusps), whose fold points and curvature signs the oracle
confirms."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from fit_region import FIT_REGION, region_settings
from hypothesis import given

import jaxchute as jc
from jaxchute._arclength import CurveJet, trace

# found by a random search over the region that fits explore: two cusps near H = 15, where
# theta_stop(H) is three-valued over 0.14 grain diameters
SWALLOWTAIL = dict(a=1.178, b=0.9057, beta=2.9133, z0=0.6459, alpha0=0.0423)


# a corrector step once carried the walk past H = 40 (31.1 -> 40.04) without a landing,
# and it walked on into layers single shooting cannot resolve (F_xx ~ -4e7 at H = 117),
# where sign changes of noise read as cusps
OVERSHOT = dict(a=3.8097, b=0.1662, beta=1.903, z0=0.0904, alpha0=0.2652)


def _walk(jet, u0, direction, end_row, end):
    run = jax.jit(lambda: trace(jet, u0, direction, 0.05, 0.3, 1e-8, end_row, end, -10.0, 64, 200))
    return run()


def _cusp_catastrophe(u):
    """F = -x^3 + a x + b: its folds are (x, 3 x^2, -2 x^3), with a cusp at x = 0."""
    x, a, b = u
    G = jnp.stack([-(x**3) + a * x + b, -3 * x**2 + a])
    J = jnp.array([[-3 * x**2 + a, x, 1.0], [-6 * x, 1.0, 0.0]])
    return CurveJet(G=G, J=J, ok=jnp.asarray(True), watch=jnp.stack([-6 * x]))


def _circle(u):
    """F = 1 - a^2 - b^2 - x^2: its folds are x = 0 on the unit circle in (a, b)."""
    x, a, b = u
    G = jnp.stack([1 - a**2 - b**2 - x**2, -2 * x])
    J = jnp.array([[-2 * x, -2 * a, -2 * b], [-2.0, 0.0, 0.0]])
    return CurveJet(G=G, J=J, ok=jnp.asarray(True), watch=jnp.stack([-2 * a]))


def test_the_walk_passes_a_cusp_and_lands_on_the_end_plane():
    c = _walk(_cusp_catastrophe, jnp.array([-1.0, 3.0, 2.0]), jnp.eye(3)[0], -jnp.eye(3)[2], 2.0)
    n = int(c.n)
    assert bool(c.reached_end) and not bool(c.failed) and 10 < n < 64
    x, a, b = np.asarray(c.u[:n]).T
    np.testing.assert_allclose(a, 3 * x**2, atol=1e-12)
    np.testing.assert_allclose(b, -2 * x**3, atol=1e-12)
    assert np.all(np.diff(x) > 0)  # through the cusp, where the (a, b) projection stops
    np.testing.assert_allclose(c.u[n - 1], [1.0, 3.0, -2.0], atol=1e-12)  # on b = -2
    signs = np.sign(np.asarray(c.watch[:n, 0]))
    assert np.count_nonzero(signs[1:] != signs[:-1]) == 1  # F_xx changes sign once


def test_the_walk_passes_a_turning_point():
    c = _walk(_circle, jnp.array([0.0, 0.0, 1.0]), jnp.eye(3)[1], jnp.eye(3)[2], -0.5)
    n = int(c.n)
    assert bool(c.reached_end) and not bool(c.failed)
    x, a, b = np.asarray(c.u[:n]).T
    np.testing.assert_allclose(a**2 + b**2, 1.0, atol=1e-12)
    np.testing.assert_allclose(x, 0.0, atol=1e-12)
    np.testing.assert_allclose([a[-1], b[-1]], [math.sqrt(0.75), -0.5], atol=1e-12)
    # a grows to 1 and turns back: the tangent's a component changes sign once
    t_a = np.sign(np.asarray(c.tangent[:n, 1]))
    assert np.count_nonzero(t_a[1:] != t_a[:-1]) == 1


@pytest.fixture(scope="module")
def paper_curve(paper):
    return jc.threshold_curve(paper, H=(2.0, 40.0))


def test_the_paper_curve_is_the_oracles_threshold(paper_curve):
    c = paper_curve
    assert c.result == jc.RESULTS.successful
    assert bool(jnp.all(c.birth)) and not bool(jnp.any(c.cusp | c.theta_turn | c.H_turn))
    assert bool(jnp.all(c.threshold))  # each point probed as theta_stop
    assert np.all(np.diff(np.asarray(c.H)) > 0) and np.all(np.diff(c.theta_stop_deg) < 0)
    assert float(c.H[0]) == 2.0 and float(c.H[-1]) == 40.0
    # from scratch: the oracle's H_stop at three of the curve's angles
    for i in (0, len(c.H) // 2, len(c.H) - 1):
        tH_ref, H_ref = oracle.h_stop(math.radians(float(c.theta_stop_deg[i])))
        np.testing.assert_allclose(float(c.H[i]), H_ref, rtol=1e-9, err_msg=str(i))
        # the oracle's tH at a fold is good to ~1e-6 (test_threshold.py)
        np.testing.assert_allclose(float(c.tH[i]), tH_ref, rtol=1e-5, err_msg=str(i))


def test_the_paper_curve_agrees_with_h_stop_theta_stop_and_hstop_curve(paper_curve, paper):
    c = paper_curve
    picked = [3, len(c.H) // 2, len(c.H) - 3]
    for i in picked:
        H, th = float(c.H[i]), float(c.theta_stop_deg[i])
        # the fold solve's own tolerance is 1e-10 (relative, a Newton step below it)
        np.testing.assert_allclose(float(jc.h_stop(th, paper)), H, rtol=1e-9)
        np.testing.assert_allclose(float(jc.theta_stop(H, paper)), th, rtol=1e-10)
    # hstop_curve's continuation in theta (4 angles: the program of its other tests)
    four = np.asarray([0] + picked)
    H = jc.hstop_curve(c.theta_stop_deg[four], paper)
    np.testing.assert_allclose(H, c.H[four], rtol=1e-9)


@pytest.fixture(scope="module")
def swallowtail():
    return jc.threshold_curve(jc.Params(**SWALLOWTAIL), H=(2.0, 40.0), throw=False)


def test_a_swallowtail_is_walked_through_and_reported(swallowtail):
    c = swallowtail
    assert c.result == jc.RESULTS.fold_curve_turns
    assert float(c.H[-1]) == 40.0
    cusps = np.nonzero(np.asarray(c.cusp))[0]
    assert cusps.size == 2 and np.all((c.H[cusps] > 14.5) & (c.H[cusps] < 15.5))
    # between the cusps the fold is a minimum of F (F_xx > 0), not a birth
    birth = np.asarray(c.birth)
    assert not birth[cusps[0] : cusps[1]].any() and birth[: cusps[0]].all()
    assert birth[cusps[1] :].all()
    # theta_stop(H) is the lowest of its three values: the outer branch walked first is not
    # it beyond its crossing with the other (the oracle finds that one's state below)
    elsewhere = np.flatnonzero(birth & ~np.asarray(c.threshold))
    assert elsewhere.size and np.all(np.abs(c.H[elsewhere] - 15.0) < 0.5)
    i = elsewhere[0]
    assert _oracle_stable(float(c.H[i]), float(c.theta_stop_deg[i]) * (1 - 2e-5), SWALLOWTAIL)
    assert np.asarray(c.threshold)[: cusps[0] - elsewhere.size].all()


def test_the_oracle_confirms_the_swallowtail(swallowtail):
    """At each point around the cusps, the oracle's F and dF/dlog tH vanish (another
    integrator) and its F_xx (central differences) has the sign the curve reports."""
    c = swallowtail
    cusps = np.nonzero(np.asarray(c.cusp))[0]
    for i in range(cusps[0] - 1, cusps[1] + 1):
        H, th, x = float(c.H[i]), math.radians(float(c.theta_stop_deg[i])), math.log(c.tH[i])
        f = lambda x: oracle.residual(math.exp(x), H, th, SWALLOWTAIL, rtol=1e-13)  # noqa: E731,B023
        h, scale = 1e-3, abs(f(x - 0.5))
        f0, fp, fm = f(x), f(x + h), f(x - h)
        assert abs(f0) < 1e-6 * scale, i
        assert abs(fp - fm) / (2 * h) < 1e-3 * scale, i
        F_xx = (fp - 2 * f0 + fm) / h**2
        assert (F_xx < 0) == bool(c.birth[i]), i
        assert abs(F_xx) > 1.0 * scale, i  # well away from zero: the sign is certain


def test_the_walk_lands_on_the_switch_even_where_a_corrector_step_crosses_it():
    c = jc.threshold_curve(jc.Params(**OVERSHOT), H=(2.0, 40.0))
    assert c.result == jc.RESULTS.successful and bool(jnp.all(c.birth))
    assert float(c.H[-1]) == 40.0 and float(jnp.max(c.H)) == 40.0
    np.testing.assert_allclose(
        float(c.theta_stop_deg[-1]), float(jc.theta_stop(40.0, jc.Params(**OVERSHOT))), rtol=1e-10
    )


# a draw of the region that fits explore where another fold curve passes within 1e-4 deg of
# the walk's near a cusp at H = 26.2: the walk, its tangent oriented along the previous one,
# went on along that curve backwards (a birth fold with H falling) and never reached H = 40
NEAR_CUSP = dict(
    a=0.3,
    b=math.exp(-0.99999),
    beta=2.578252091048693,
    alpha0=0.11150368645579527,
    z0=0.4091740327880844,
)


def test_the_walk_stays_on_its_curve_where_another_passes_near_a_cusp():
    """The walk reaches H = 40 through the cusp and the turning points it reports; no point
    is a birth fold walked with H falling (the tangent's orientation lost); before the cusp
    it is the oracle's theta_stop from scratch."""
    params = jc.Params(**NEAR_CUSP)
    c = jc.threshold_curve(params, H=(2.0, 40.0), throw=False)
    assert c.result == jc.RESULTS.fold_curve_turns and float(c.H[-1]) == 40.0
    cusps = np.nonzero(np.asarray(c.cusp))[0]
    assert cusps.size >= 1 and 26.0 < float(c.H[cusps[0]]) < 26.5
    birth, H = np.asarray(c.birth), np.asarray(c.H)
    assert birth[: cusps[0]].all() and not np.any(birth[1:] & (np.diff(H) < 0))
    i = int(np.searchsorted(H[: cusps[0]], 20.0))  # a thin layer, where the oracle is sure
    _, th_o = oracle.theta_stop(float(H[i]), NEAR_CUSP, hi=math.radians(70.0))
    np.testing.assert_allclose(float(c.theta_stop_deg[i]), math.degrees(th_o), rtol=1e-9)


# a draw of the region where a branch of states at tH ~ 1e-5 (1e-8 by H = 40) is born below
# the walked fold curve from H ~ 25 on: the walk ended at 14.593 deg, `successful`, and
# theta_stop(40) from scratch is 14.489 (the oracle's birth too)
BRANCH_BELOW = dict(
    a=7.497655539499707,
    b=0.40838995452697346,
    beta=3.999432905021335,
    alpha0=0.012782698291670945,
    z0=1.0,
)


def _oracle_stable(H, theta_deg, par):
    """Whether the oracle's 400-point scan (tH from 1e-10) has a root its spectrum calls
    stable."""
    th = math.radians(theta_deg)
    return any(oracle.leading_eigenvalue(x, H, th, par) < 0 for x in oracle.roots(H, th, par))


def test_a_walk_that_leaves_the_threshold_says_so_point_by_point():
    """The walked birth folds from H ~ 25 on are not theta_stop: the oracle finds a stable
    state 2e-5 below the first of them, and none 2e-5 below the last one flagged as the
    threshold; the status says so, and theta_stop(40) from scratch is the oracle's birth."""
    params = jc.Params(**BRANCH_BELOW)
    c = jc.threshold_curve(params, H=(2.0, 40.0), throw=False)
    assert c.result == jc.RESULTS.threshold_elsewhere and float(c.H[-1]) == 40.0
    assert bool(jnp.all(c.birth))
    threshold = np.asarray(c.threshold)
    first = int(np.argmin(threshold))  # the first point that is not theta_stop
    assert threshold[:first].all() and not threshold[first:].any()
    assert 20.0 < float(c.H[first]) < 30.0
    H_out, th_out = float(c.H[first]), float(c.theta_stop_deg[first])
    assert _oracle_stable(H_out, th_out * (1 - 2e-5), BRANCH_BELOW)
    H_in, th_in = float(c.H[first - 1]), float(c.theta_stop_deg[first - 1])
    assert not _oracle_stable(H_in, th_in * (1 - 2e-5), BRANCH_BELOW)
    end = jc.theta_stop(40.0, params, full_output=True)
    th = float(end.theta_stop_deg)
    assert th < float(c.theta_stop_deg[-1]) - 0.1
    assert _oracle_stable(40.0, th * (1 + 2e-5), BRANCH_BELOW)
    assert not _oracle_stable(40.0, th * (1 - 2e-5), BRANCH_BELOW)


# the fold's tH falls to 1e-9 by H = 40: the root scan's lower end (1e-10) is near, and the
# bracketing search from scratch fails there (from H = 39.8 on), as does the rescue by
# multiple shooting from a thinner layer
SCAN_FLOOR = dict(a=6.605759344440733, b=1.0, beta=1.1, alpha0=0.005, z0=1.0)


@pytest.mark.slow  # theta_stop's last resort is a program of its own (about 20 s)
def test_theta_stop_walks_the_fold_curve_where_its_search_fails():
    params = jc.Params(**SCAN_FLOOR)
    out = jc.theta_stop(40.0, params, full_output=True)
    assert out.result == jc.RESULTS.successful and float(out.tH) < 2e-9
    c = jc.threshold_curve(params, H=(2.0, 40.0))  # another walk, from H = 2 (not 5)
    np.testing.assert_allclose(float(out.theta_stop_deg), c.theta_stop_deg[-1], rtol=1e-10)
    # its derivatives are the implicit function theorem's at that fold
    g = jax.grad(lambda p: jc.theta_stop(40.0, p))(params)
    e = 1e-6

    def at(b):
        return float(jc.theta_stop(40.0, jc.Params(**{**SCAN_FLOOR, "b": b})))

    np.testing.assert_allclose(float(g.b), (at(1.0 + e) - at(1.0 - e)) / (2 * e), rtol=1e-6)


def test_bad_arguments_are_refused_before_any_computation(paper):
    with pytest.raises(ValueError, match=r"Argument `H`.*\[40.0, 2.0\]"):
        jc.threshold_curve(paper, H=(40.0, 2.0))
    with pytest.raises(ValueError, match="Argument `H`"):
        jc.threshold_curve(paper, H=(-1.0, 2.0))
    with pytest.raises(ValueError, match=r"Argument `H` = \[50.0, 1000.0\].*fold_H_switch"):
        jc.threshold_curve(paper, H=(50.0, 1000.0))
    no_ms = jc.Options(fold_H_switch=float("inf"))
    with pytest.raises(ValueError, match=r"fold_H_switch = inf.*H_switch = 80.0"):
        jc.threshold_curve(paper, H=(2.0, 200.0), options=no_ms)
    with pytest.raises(ValueError, match="n_thick"):
        jc.threshold_curve(paper, n_thick=0)


def test_the_figure_draws_the_walk_and_marks_its_cusps(swallowtail):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxchute.plot import _fold_curve_on

    fig, ax = plt.subplots()
    _fold_curve_on(ax, swallowtail)
    lines = {line.get_label(): line for line in ax.get_lines()}
    plt.close(fig)
    walk = lines["fold curve (threshold_curve)"]
    np.testing.assert_array_equal(walk.get_xdata(), swallowtail.theta_stop_deg)
    np.testing.assert_array_equal(walk.get_ydata(), swallowtail.H)
    crosses = lines["cusp / turning point"]
    np.testing.assert_array_equal(crosses.get_ydata(), swallowtail.H[swallowtail.cusp])
    assert "  multiple shooting" not in lines  # a walk to H = 40: single shooting only


# The region that fits of experimental H_stop laws explore (log-uniform draws). Of 180
# random draws (2026-12-18) 176 walked to H = 40 without a feature, 4 through cusps.
@pytest.mark.slow
@region_settings(20)
@given(**FIT_REGION)
def test_the_walk_over_the_region_that_fits_explore(a, b, beta, alpha0, z0):
    """The walk from H = 2 reaches H = 40 (successful, or through features it reports), and
    where it has none its end is theta_stop(40) from scratch."""
    params = jc.Params(a=a, b=b, beta=beta, alpha0=alpha0, z0=z0)
    c = jc.threshold_curve(params, H=(2.0, 40.0), throw=False)
    start = jc.theta_stop(2.0, params, full_output=True, throw=False)
    if start.result != jc.RESULTS.successful:
        assert c.result == start.result and c.H.shape[0] == 0
        return
    turns = (jc.RESULTS.successful, jc.RESULTS.fold_curve_turns, jc.RESULTS.threshold_elsewhere)
    assert c.result in turns
    assert float(c.H[-1]) == 40.0
    # a birth fold said not to be theta_stop has a stable state below it, by the oracle
    par = dict(a=a, b=b, beta=beta, alpha0=alpha0, z0=z0)
    elsewhere = np.flatnonzero(np.asarray(c.birth) & ~np.asarray(c.threshold))
    if c.result != jc.RESULTS.fold_curve_turns:
        assert (elsewhere.size > 0) == (c.result == jc.RESULTS.threshold_elsewhere)
    if elsewhere.size:
        i = elsewhere[0]
        assert _oracle_stable(float(c.H[i]), float(c.theta_stop_deg[i]) * (1 - 2e-5), par)
    feature = np.asarray(c.cusp | c.theta_turn | c.H_turn)
    first = int(np.argmax(feature)) if feature.any() else len(feature)
    assert np.asarray(c.birth)[:first].all()
    if c.result == jc.RESULTS.successful:
        assert not feature.any() and bool(jnp.all(c.birth))
        # (where the search from scratch fails, honestly, the walk still answers: seen at
        # a = 6.61, b = 1, beta = 1.1, alpha0 = 0.005, z0 = 1)
        end = jc.theta_stop(40.0, params, full_output=True, throw=False)
        if end.result == jc.RESULTS.successful:
            np.testing.assert_allclose(c.theta_stop_deg[-1], end.theta_stop_deg, rtol=1e-9)
        else:
            assert end.result == jc.RESULTS.not_converged


def _failed_threshold(result, n=None):
    """A Threshold of status `result` (n of them, stacked, if n is given)."""
    nan = jnp.asarray(jnp.nan)
    one = jc.Threshold(H_stop=nan, theta_stop_deg=nan, tH=nan, result=result)
    return one if n is None else jax.vmap(lambda _: one)(jnp.arange(n))


def test_a_start_that_fails_gives_no_point_and_its_status(monkeypatch, paper):
    """(No input found where theta_stop fails at a thin layer of a valid model: the branch
    is forced.) The start's status is the curve's; `not_converged` raises."""
    import jaxchute._threshold_curve as tc

    failed = _failed_threshold(jc.RESULTS.beyond_range)
    monkeypatch.setattr(tc, "theta_stop", lambda *a, **k: failed)
    c = jc.threshold_curve(paper, throw=False)
    assert c.result == jc.RESULTS.beyond_range and c.H.shape == (0,)
    failed = _failed_threshold(jc.RESULTS.not_converged)
    monkeypatch.setattr(tc, "theta_stop", lambda *a, **k: failed)
    with pytest.raises(RuntimeError, match="threshold_curve: the Newton iteration"):
        jc.threshold_curve(paper)


def test_a_multiple_shooting_link_that_fails_ends_the_curve_not_converged(
    monkeypatch, paper, paper_curve
):
    """(Forced, as above.) The points walked are kept, none of the chain's, and the status
    says the curve did not reach H[1]."""
    import jaxchute._threshold_curve as tc

    monkeypatch.setattr(
        tc, "theta_stop_chain", lambda H, *a: _failed_threshold(jc.RESULTS.not_converged, 3)
    )
    c = jc.threshold_curve(paper, H=(2.0, 1000.0), n_thick=3, throw=False)
    assert c.result == jc.RESULTS.not_converged
    np.testing.assert_array_equal(c.H, paper_curve.H)  # the walk to H = 40 alone
    assert not bool(jnp.any(c.multiple_shooting))
