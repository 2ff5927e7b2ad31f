"""Thresholds of thick layers: the stable branch's fold curve, followed by multiple shooting
from H = `Options.fold_H_switch` (40). Mostly at the parameters that fits of experimental
H_stop data reach (fits/README.md), harder than the paper's: above H of about 45 the root
landscape is a staircase of narrow pairs, and folds of other kinds (a dip of F below zero,
which births two unstable states) lie within 0.003 deg of the stable branch's fold. Checked
against the independent oracle, which decides stability on its own."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from fit_region import FIT_REGION, FITTED, region_settings
from hypothesis import example, given
from hypothesis import strategies as st

import jaxchute as jc
from jaxchute import _folds, _threshold


def _oracle_has_stable_state(H, theta_deg, par):
    """A dense independent scan of F (3000 points in tH from 0.2 to 1, the range of these
    models' marginal states: checked by scans from 1e-3 to 10) and the oracle's own
    stability of every root: whether one is stable. (At H = 80 the pair just above the
    fold is 0.1 % wide in tH: a scan over decades would step over it.)"""
    th = math.radians(theta_deg)
    roots = oracle.roots(H, th, par, n=3000, lo=0.2, hi=1.0)
    return any(oracle.leading_eigenvalue(x, H, th, par) < 0 for x in roots)


# (dataset, H): forterre at 55 and 57.5 is where the single-shooting search of earlier
# versions failed and a continuation landed on a dip fold 0.002 deg too high. At 80 for
# pouliquen, 4e-4 deg below the stable branch's fold, another fold of a maximum of F
# births a pair of unstable states (the oracle: at 21.4496 deg two roots, both unstable;
# at 21.4500 four, the largest stable).
CASES = [
    ("forterre_pouliquen_2003", 55.0),
    ("forterre_pouliquen_2003", 57.5),
    ("pouliquen_forterre_2002", 80.0),
]


@pytest.mark.parametrize("name,H", CASES)
def test_theta_stop_is_the_birth_of_the_stable_state(name, H):
    par = FITTED[name]
    out = jc.theta_stop(H, jc.Params(**par), full_output=True)
    assert out.result == jc.RESULTS.successful
    th = float(out.theta_stop_deg)
    # 2e-5 relative (4e-4 deg): the other folds lie 2e-3 deg above or 4e-4 deg below; the
    # fold's own error is below 1e-9 deg
    assert _oracle_has_stable_state(H, th * (1 + 2e-5), par)
    assert not _oracle_has_stable_state(H, th * (1 - 2e-5), par)


# 4-5 s each since 2026-12-17 (night), with theta_c's program compiled by test_thick_layers
@pytest.mark.parametrize("name", sorted(FITTED))
def test_theta_c_and_thick_thresholds_at_fitted_parameters(name):
    params = jc.Params(**FITTED[name])
    lim = jc.theta_c(params)
    assert lim.result == jc.RESULTS.successful
    # converged: the change from H = 500 to 1000 is far below any experiment's resolution
    assert float(lim.error_deg) < 1e-9
    th = np.asarray(lim.theta_stop_deg)
    assert np.all(np.diff(th) < 1e-11)
    # above the bulk bound, below the threshold of every thinner layer
    th80 = float(jc.theta_stop(80.0, params))
    assert float(lim.theta_inf_deg) < float(lim.theta_c_deg) < th80


# In CI since 2026-12-17, out again on 2026-12-18 (30-45 s, when the suite passed 6
# minutes), back the same day once the thick h_stop started from the thin layers' theta_stop
# program (`_threshold._run_h_stop`: one program of its own, about 11 s to compile)
def test_h_stop_of_a_thick_layer_follows_the_fold_curve():
    """Above H = fold_H_switch, h_stop follows the fold curve (single shooting found no
    fold there at these parameters): checked against the oracle, a stable state 1.5 %
    thicker and none 1.5 % thinner (theta_stop moves by 4e-4 deg over that), and against
    theta_stop, its inverse."""
    par = FITTED["forterre_pouliquen_2003"]
    params = jc.Params(**par)
    out = jc.h_stop(22.655, params, full_output=True)
    assert out.result == jc.RESULTS.successful
    H = float(out.H_stop)
    assert 40.0 < H < 80.0
    np.testing.assert_allclose(float(jc.theta_stop(H, params)), 22.655, rtol=0, atol=1e-11)
    assert _oracle_has_stable_state(H * 1.015, 22.655, par)
    assert not _oracle_has_stable_state(H / 1.015, 22.655, par)


@pytest.mark.slow  # 30 s: compiles the thick path of h_stop on its own
def test_thick_h_stop_answers_a_fold_thinner_than_the_switch():
    """h_stop's single-shooting sweep ends at the first grid value above fold_H_switch
    (41): a fold it does not bracket is the fold curve's. Where the sweep misses a narrow
    pair just above a fold thinner than 40, the fold curve must start below the answer:
    the anchor at 40 is then on the flowing side (theta_stop(40) < theta) and a layer 4
    times thinner is taken. Forced here by calling the thick path at 20.5 and 21 deg
    (H_stop 30.4 and 19.1), it gives single shooting's answer."""
    import jax

    from jaxchute._inputs import prepare_params
    from jaxchute._threshold import _thick_h_stop

    params, options = prepare_params(jc.Params()), jc.Options()
    thick = jax.jit(lambda th: _thick_h_stop(th, params, options, True))
    for theta_deg in (20.5, 21.0):
        x, H, ok, beyond, determined, _ = thick(np.deg2rad(theta_deg))
        assert bool(ok) and not bool(beyond) and bool(determined)
        single = float(jc.h_stop(theta_deg))
        assert single < jc.Options().fold_H_switch
        # multiple shooting's fold against single shooting's: 1e-11 measured
        np.testing.assert_allclose(float(H), single, rtol=1e-9)


@pytest.mark.slow  # 90 s: the one program of every angle, fold curve included
def test_h_stop_under_jit_equals_the_concrete_calls():
    """Under the caller's `jit` h_stop is one program ("both": single shooting and, where
    it leaves the fold to the curve, the curve); a concrete call runs single shooting's
    program and, for a thick layer, the fold curve's alone. The same answers: a thin
    layer, a thick one (H_stop 60) and an angle between theta_inf and theta_c."""
    import jax

    traced = jax.jit(lambda th: jc.h_stop(th, full_output=True, throw=False))
    for theta_deg in (22.0, 20.1, 19.9):
        a, b = traced(theta_deg), jc.h_stop(theta_deg, full_output=True, throw=False)
        assert a.result == b.result
        np.testing.assert_allclose(float(a.H_stop), float(b.H_stop), rtol=1e-13)
    assert b.result == jc.RESULTS.beyond_range and np.isinf(float(b.H_stop))


# (back in CI with the test above: 1 s, its programs compiled)
def test_beyond_range_between_theta_inf_and_theta_c():
    """theta_inf (19.79 deg) < 19.9 deg < theta_c (20.001 deg), paper's parameters: the fold
    curve never reaches the angle up to H_max = 1000, so H_stop is infinite, with the status
    `beyond_range` (not a failure: throw=True returns it); below theta_inf, `jammed`."""
    r = jc.h_stop(19.9, full_output=True)
    assert r.result == jc.RESULTS.beyond_range and np.isinf(float(r.H_stop))
    below = jc.h_stop(19.5, full_output=True, throw=False)
    assert below.result == jc.RESULTS.jammed and np.isinf(float(below.H_stop))


# (back in CI with the tests above: 3 s, 18 s when every threshold compiled its own copy
# of the thin layers' search)
def test_h_stop_near_theta_c_says_how_well_it_is_determined():
    """Near theta_c theta_stop(H) is flat (paper's parameters: 4e-11 rad per e-fold of H
    at H = 300), so theta_stop's own error (about 5e-14 rad) leaves H_stop undetermined
    beyond 1e-9, the documented accuracy: at the angle theta_stop(300) h_stop answers a
    thickness where theta_stop equals the angle to that error, with `ill_conditioned`,
    never `successful`. At theta_stop(120) it is determined (measured 5e-13)."""
    th120, th300 = float(jc.theta_stop(120.0)), float(jc.theta_stop(300.0))
    good = jc.h_stop(th120, full_output=True)
    assert good.result == jc.RESULTS.successful
    np.testing.assert_allclose(float(good.H_stop), 120.0, rtol=1e-9)
    flat = jc.h_stop(th300, full_output=True)  # no raise: the value is still an answer
    assert flat.result == jc.RESULTS.ill_conditioned
    H = float(flat.H_stop)
    assert 120.0 < H < 1000.0
    np.testing.assert_allclose(float(jc.theta_stop(H)), th300, rtol=0, atol=1e-11)


def test_theta_stop_of_a_thin_layer_where_single_shooting_fails():
    """A random draw where single shooting's fold Newton at H = 40 diverged (`not_converged`
    before): theta_stop then follows the fold curve from a layer 4 times thinner, and it is
    the birth of the stable state by the oracle's dense scan and stability."""
    par = dict(a=1.0163, b=0.16456, beta=2.1779, alpha0=0.05, z0=0.65358)
    out = jc.theta_stop(40.0, jc.Params(**par), full_output=True)
    assert out.result == jc.RESULTS.successful
    th = float(out.theta_stop_deg)
    assert _oracle_has_stable_state(40.0, th * (1 + 2e-5), par)
    assert not _oracle_has_stable_state(40.0, th * (1 - 2e-5), par)


# A draw of the region that fits explore where the stable pair shares its positive run of F
# with a smaller pair born just above it: the bisections followed the smaller pair's hump,
# and Newton found that pair's fold, 0.09 deg above the stable state's birth at H = 20 (and
# at 56.5 deg an H_stop of 18.08 for 15.198), with a good status.
SHARED_RUN = dict(
    a=0.30093431964103246,
    b=0.5865834404678806,
    beta=2.7568725033690407,
    alpha0=0.007351022790071983,
    z0=0.30523728950397494,
)


def test_theta_stop_is_the_stable_pairs_birth_where_a_smaller_pair_shares_its_run():
    """theta_stop equals the oracle's fold from its own grid of angles to 1e-10 relative
    (the claim), and the oracle finds the stable state born there: one 2e-5 above, none
    2e-5 below (a stable state lies below the smaller pair's fold at 56.336 deg)."""
    _assert_the_oracles_theta_stop(20.0, SHARED_RUN, hi_deg=60.0)


@jax.jit
def _estimated_error(u, H, params):
    """`_folds.fold_error` of theta_stop's fold u = (log tH, theta) at H, and whether the
    fold is determined with its Jacobian's F_theta as it is and 1e4 times smaller."""
    options = jc.Options()
    J = _folds.fold_system(u, H, params, options, "theta").J
    Js = jnp.stack([J, J.at[0, 1].multiply(1e-4)])  # (vmapped: one call site of the check)
    determined = jax.vmap(
        lambda j: _folds.fold_determined(u, j, H, params, options, "theta", True)
    )
    return _folds.fold_error(u, J, H, params, options, "theta"), determined(Js)


def _assert_the_oracles_theta_stop(H, par, hi_deg):
    """theta_stop(H) is `successful`, equals the oracle's fold from its own grid of angles
    (up to `hi_deg`) to 1e-10 relative, and is the birth of a stable state by the oracle's
    scans and stability (one 2e-5 above, none 2e-5 below). Its estimated error
    (`fold_error`: F integrated at a tenth of the tolerances, over F_theta) is its distance
    from the oracle's fold within a factor of 3 either way (the oracle's fold has an error
    of its own), and below the documented 1e-9; where F_theta were 1e4 times smaller (a
    turning point of the fold curve near) it would not be determined."""
    params = jc.Params(**par)
    out = jc.theta_stop(H, params, full_output=True)
    assert out.result == jc.RESULTS.successful
    th = float(out.theta_stop_deg)
    tH_o, th_o = oracle.theta_stop(H, par, hi=math.radians(hi_deg))
    np.testing.assert_allclose(th, math.degrees(th_o), rtol=1e-10)
    u = jnp.array([math.log(float(out.tH)), math.radians(th)])
    err, (determined, flat_determined) = _estimated_error(u, jnp.asarray(H), params)
    distance = abs(math.radians(th) - th_o) / th_o
    print(f"estimated {float(err):.3e}, distance from the oracle {distance:.3e}")
    assert distance / 3.0 <= float(err) <= max(3.0 * distance, 1e-13) and float(err) < 1e-9
    assert bool(determined) and not bool(flat_determined)
    # at a fold F_x = 0: tH is determined only to about the square root of theta's error
    np.testing.assert_allclose(float(out.tH), tH_o, rtol=1e-6)
    assert _oracle_stable_near(H, th * (1 + 2e-5), par, tH_o)
    assert not _oracle_stable_near(H, th * (1 - 2e-5), par, tH_o)


def test_h_stop_is_the_stable_pairs_birth_where_a_smaller_pair_shares_its_run():
    """The same landscape at fixed angle: the oracle finds a stable state 2e-5 above H_stop
    and none 2e-5 below (its states at 16, 17 and 18 are stable, above the 15.198 found)."""
    theta = 56.5
    out = jc.h_stop(theta, jc.Params(**SHARED_RUN), full_output=True)
    assert out.result == jc.RESULTS.successful
    H, tH = float(out.H_stop), float(out.tH)
    assert 15.0 < H < 15.4
    assert _oracle_stable_near(H * (1 + 2e-5), theta, SHARED_RUN, tH)
    assert not _oracle_stable_near(H * (1 - 2e-5), theta, SHARED_RUN, tH)


# A draw at the edge of the region (b = 1, beta = 4) where single shooting's fold at H = 40
# (65.916 deg) is the birth of a pair whose upper root is unstable; it was `successful`.
UNSTABLE_PAIR = dict(
    a=0.3671429829000621, b=1.0, beta=4.0, alpha0=0.10313209454955184, z0=0.13591409142295227
)


def test_a_fold_whose_upper_root_is_unstable_is_not_the_threshold():
    """The search refuses that fold (the probe above it finds the pair's upper root
    unstable, as the oracle does: every root at 65.92 deg is unstable), and theta_stop(40)
    follows the fold curve from a thinner layer instead: the birth of a stable state by the
    oracle's own scans and stability, below theta_stop(20) as it must be."""
    params = jc.Params(**UNSTABLE_PAIR)
    out = jc.theta_stop(40.0, params, full_output=True)
    assert out.result == jc.RESULTS.successful
    th, tH = float(out.theta_stop_deg), float(out.tH)
    assert abs(th - 65.916) > 1.0
    assert _oracle_stable_near(40.0, th * (1 + 2e-5), UNSTABLE_PAIR, tH)
    assert not _oracle_stable_near(40.0, th * (1 - 2e-5), UNSTABLE_PAIR, tH)
    assert th < float(jc.theta_stop(20.0, params))


# A draw of the region where the stable pair is born 0.03 deg below another pair's fold and
# its roots part by 1.7 e-folds within 0.06 % above its birth: the bisections lost the hump's
# top at once, Newton failed from the grid's bracket, and the rescue (multiple shooting from
# H = 5) ended on the other pair's fold, 43.328 deg, with a good status.
WIDE_BIRTH = dict(
    a=1.0,
    b=0.7357588823428847,
    beta=3.6463019596023134,
    alpha0=0.007450037173780201,
    z0=0.7357588823428847,
)


def test_theta_stop_where_the_bisections_lose_the_hump_falls_back_to_the_sweeps_test():
    """theta_stop(20) is the oracle's (its fold to 1e-10 relative, and its birth)."""
    _assert_the_oracles_theta_stop(20.0, WIDE_BIRTH, hi_deg=50.0)


@pytest.mark.slow  # slow: the probes' own program (about 8 s of compilation)
def test_a_thin_layers_chained_fold_that_is_no_birth_is_refused():
    """The rescue's chain from H = 5 to 20 (multiple shooting) at WIDE_BIRTH ends on the
    other pair's fold, 43.328 deg, `successful` by the chain's own checks; the probes of a
    thin layer's chained fold refuse it (the oracle finds a stable state 2e-5 below it)."""
    params, options = jc.Params(**WIDE_BIRTH), jc.Options()
    anchor = jc.theta_stop(5.0, params, full_output=True)
    u_a = np.array([math.log(float(anchor.tH)), math.radians(float(anchor.theta_stop_deg))])
    H = np.full(3, 20.0)
    chained = _threshold.theta_stop_from_anchor(u_a, 5.0, H, params, options)
    assert np.all(np.asarray(chained.result._value) == jc.RESULTS.successful._value)
    th = float(chained.theta_stop_deg[0])
    np.testing.assert_allclose(th, 43.328, atol=1e-3)
    assert _oracle_stable_near(20.0, th * (1 - 2e-5), WIDE_BIRTH, float(chained.tH[0]))
    probed = _threshold.born_in_thin_layers(chained, 5.0, H, params, options)
    assert np.all(np.asarray(probed.result._value) == jc.RESULTS.not_converged._value)
    assert np.all(np.isnan(np.asarray(probed.theta_stop_deg)))


# A draw (b = 1) where the search at H = 40 fails on a branch of small-tH states (5e-4 and
# 2e-6), and theta_stop's rescue (multiple shooting from H = 10) ended at 37.0403156 deg,
# `successful`, with the oracle's stable state at tH 5.2e-4 1e-5 below it.
SMALL_TH_BRANCH = dict(
    a=3.602427072449589,
    b=0.9999999999999998,
    beta=2.370180967416436,
    alpha0=math.exp(-2.00001),
    z0=0.48522029465269995,
)


@pytest.mark.slow  # the rescue fails too, so theta_stop's last resort (the walk) compiles
def test_a_rescue_that_steps_over_a_small_th_branch_is_refused():
    """theta_stop(40) is either the birth of the stable state by the oracle (none below, one
    above) or honestly `not_converged`; never the rescue's 37.0403156 deg."""
    out = jc.theta_stop(40.0, jc.Params(**SMALL_TH_BRANCH), full_output=True, throw=False)
    th = math.radians(37.040315634481615 * (1 - 1e-5))
    assert any(  # the oracle's state below the rescue's fold
        oracle.leading_eigenvalue(x, 40.0, th, SMALL_TH_BRANCH) < 0
        for x in oracle.roots(40.0, th, SMALL_TH_BRANCH)
    )
    if out.result == jc.RESULTS.successful:
        theta, tH = float(out.theta_stop_deg), float(out.tH)
        assert _oracle_stable_near(40.0, theta * (1 + 2e-5), SMALL_TH_BRANCH, tH)
        assert not _oracle_stable_near(40.0, theta * (1 - 2e-5), SMALL_TH_BRANCH, tH)
    else:
        assert out.result == jc.RESULTS.not_converged and math.isnan(float(out.theta_stop_deg))


def _oracle_stable_near(H, theta_deg, par, tH):
    """Whether the oracle finds a stable state at (H, theta): its roots from a 400-point
    scan over all of tH and a 600-point scan of tH x [0.7, 1.4] (where the marginal state
    at tH is born), each checked by its own stability computation."""
    th = math.radians(theta_deg)
    roots = np.concatenate(
        [oracle.roots(H, th, par), oracle.roots(H, th, par, n=600, lo=0.7 * tH, hi=1.4 * tH)]
    )
    return any(oracle.leading_eigenvalue(x, H, th, par) < 0 for x in roots)


# The region that fits of experimental H_stop laws explore (log-uniform draws). Slow: each
# example costs four thresholds (the thick ones follow the fold curve to H = 80 and 300)
# and the oracle's checks of the thin ones.
@pytest.mark.slow
@region_settings(10)
@given(**FIT_REGION)
def test_theta_stop_over_the_region_that_fits_explore(a, b, beta, alpha0, z0):
    """theta_stop at H = 5, 20, 80 and 300: finite with a good status, or NaN with an
    honest one; falling with H and above theta_inf; at H = 5 and 20 the birth of the
    stable state by the oracle (a stable state 2e-5 relative above, none below)."""
    par = dict(a=a, b=b, beta=beta, alpha0=alpha0, z0=z0)
    params = jc.Params(**par)
    found = []
    for H in (5.0, 20.0, 80.0, 300.0):
        out = jc.theta_stop(H, params, full_output=True, throw=False)
        th = float(out.theta_stop_deg)
        if out.result == jc.RESULTS.successful:
            assert math.isfinite(th)
            found.append(th)
            if H <= 20.0:
                tH = float(out.tH)
                assert _oracle_stable_near(H, th * (1 + 2e-5), par, tH), H
                assert not _oracle_stable_near(H, th * (1 - 2e-5), par, tH), H
        else:
            honest = (jc.RESULTS.not_converged, jc.RESULTS.beyond_range)
            assert math.isnan(th) and out.result in honest, (H, out.result)
    # falling, to theta_stop's accuracy (1e-10 relative): where theta_c is reached by H = 80
    # (a = 3.60, b = 1, beta = 2.37, alpha0 = 0.135, z0 = 0.485) theta_stop(80) and (300)
    # agree to 2e-12 deg
    found = np.asarray(found)
    assert np.all(np.diff(found) < 1e-10 * found[1:])
    assert min(found, default=90.0) > float(jc.theta_inf(params))


# h_stop over the same region, at random angles (slow: thresholds beyond H = 40 compile the
# fold curve's program once).
@pytest.mark.slow
@region_settings(10)
@given(**FIT_REGION, dtheta=st.floats(0.05, 20.0))
# 2026-12-23: a thin steep layer's fold (H_stop 0.1935, theta 39.65 deg), 1.3e-10 from the
# fold at rtol 1e-13, that the conditioning check flagged `ill_conditioned` while its
# estimate was 1.2-13 times the error (10 times looser tolerances; a tenth of them since:
# 0.9 times, `successful`). An ill-conditioned fold's kept value is checked as a successful one
@example(
    a=1.0,
    b=0.09813748743154316,
    beta=1.7361800737231294,
    alpha0=0.06489298310360521,
    z0=0.09497586569630381,
    dtheta=18.135537057349726,
)
def test_h_stop_over_the_region_that_fits_explore(a, b, beta, alpha0, z0, dtheta):
    """h_stop at theta_inf + dtheta: finite with a good status, or an honest status; where
    H_stop <= 40 (single shooting, which the oracle resolves) the birth of the stable
    state by the oracle (a stable state 2e-5 relative above in H, none below), also for an
    `ill_conditioned` fold, whose value is kept."""
    par = dict(a=a, b=b, beta=beta, alpha0=alpha0, z0=z0)
    params = jc.Params(**par)
    theta = float(jc.theta_inf(params)) + dtheta
    if theta >= 89.0:
        return
    out = jc.h_stop(theta, params, full_output=True, throw=False)
    H = float(out.H_stop)
    if out.result in (jc.RESULTS.successful, jc.RESULTS.ill_conditioned):
        assert math.isfinite(H) and H > 0
        if H <= 40.0:
            tH = float(out.tH)
            assert _oracle_stable_near(H * (1 + 2e-5), theta, par, tH), H
            assert not _oracle_stable_near(H * (1 - 2e-5), theta, par, tH), H
    else:
        honest = [
            (jc.RESULTS.not_converged, math.isnan(H)),
            (jc.RESULTS.beyond_range, H == math.inf),
        ]
        assert any(out.result == r and ok for r, ok in honest), (H, out.result)
