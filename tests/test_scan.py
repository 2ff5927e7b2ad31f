"""Batched phase-diagram scans: equal to pointwise solves, broadcasting, padding."""

import math

import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from fit_region import FIT_REGION, FITTED, region_settings
from hypothesis import example, given
from hypothesis import strategies as st

import jaxchute as jc

H = [40.0, 5.0, 40.0, 11.0, 40.0]
THETA = [22.5, 21.0, 20.55, 22.0, 26.5]


def test_phase_diagram_matches_pointwise(fig2_solutions, paper):
    pd = jc.phase_diagram(jnp.array(H), jnp.array(THETA), paper, chunk_size=4)
    assert pd.flowing.shape == (5,)
    expected_flowing = [True, False, True, True, True]
    np.testing.assert_array_equal(np.asarray(pd.flowing), expected_flowing)
    for i, th in ((0, 22.5), (2, 20.55), (4, 26.5)):
        sol = fig2_solutions[th]
        np.testing.assert_allclose(float(pd.tH[i]), float(sol.tH), rtol=1e-10)
        assert int(pd.n_roots[i]) == int(sol.states.n_roots)
    assert np.isnan(float(pd.tH[1])) and int(pd.n_roots[1]) == 0
    assert np.all(np.asarray(pd.every_root_sought))  # thin layers: a scan for every root
    assert jc.result_messages(pd.result)[1] == jc.RESULTS[jc.RESULTS.jammed]
    # the oracle's upper root of the top pair (none where jammed)
    for i in (0, 3):
        tH = oracle.roots(H[i], np.deg2rad(THETA[i]), n=200)[-1]
        np.testing.assert_allclose(float(pd.tH[i]), tH, rtol=1e-10)
    assert len(oracle.roots(H[1], np.deg2rad(THETA[1]), n=200)) == 0
    # a batch of 3 is padded to 4 (a power of two): the program above, no other, and the
    # same answers (its padding lane skipped)
    from jaxchute import _programs

    before = set(_programs._loaded)
    assert before  # the stored programs of this process (the cache is on in the tests)
    three = jc.phase_diagram(jnp.array(H[:3]), jnp.array(THETA[:3]), paper)
    assert set(_programs._loaded) == before
    np.testing.assert_array_equal(np.asarray(three.tH), np.asarray(pd.tH[:3]))
    np.testing.assert_array_equal(np.asarray(three.n_roots), np.asarray(pd.n_roots[:3]))


@pytest.mark.parametrize("name", ["paper", "forterre_pouliquen_2003"])
def test_below_the_bulk_bound_no_state_exists(name):
    """Below theta_inf no layer has a steady state (heating below dissipation at every
    depth): `phase_diagram` says so without a scan (jammed, no roots, every root sought),
    and the oracle's own scan of F finds no sign change there. Thin layers, the program of
    the test above (chunks of 4); the thick ones are in the slow test below."""
    params = jc.Params(**FITTED.get(name, {}))
    bound = np.rad2deg(oracle.theta_inf(params_dict(params)))
    np.testing.assert_allclose(float(jc.theta_inf(params)), bound, rtol=1e-10)
    H = np.array([5.0, 40.0, 80.0, 20.0])
    theta = np.array([bound - 1e-3, bound - 0.1, bound - 2.0, 10.0])
    pd = jc.phase_diagram(jnp.array(H), jnp.array(theta), params, chunk_size=4)
    assert not np.any(np.asarray(pd.flowing)) and np.all(np.isnan(np.asarray(pd.tH)))
    np.testing.assert_array_equal(np.asarray(pd.n_roots), 0)
    assert np.all(np.asarray(pd.every_root_sought))
    assert set(jc.result_messages(pd.result)) == {jc.RESULTS[jc.RESULTS.jammed]}
    for h, th in zip(H[:3], theta[:3], strict=True):
        assert len(oracle.roots(h, np.deg2rad(th), params_dict(params), n=120)) == 0, (h, th)


def params_dict(params):
    return {k: float(getattr(params, k)) for k in ("a", "b", "beta", "alpha0", "z0")}


@pytest.mark.slow  # a program of its own (~10 s of compilation): the CI's CPU runs lanes = 1
def test_phase_diagram_in_lock_step_lanes_broadcasts(paper):
    """lanes = the chunk (the accelerators' default: one vmapped batch), a column of H
    against a row of angles: the verdicts and the state of the sequential lanes."""
    grid = jc.phase_diagram(
        jnp.array([[5.0], [40.0]]), jnp.array([21.0, 22.5]), paper, chunk_size=4, lanes=4
    )
    assert grid.flowing.shape == (2, 2)
    np.testing.assert_array_equal(np.asarray(grid.flowing), [[False, False], [True, True]])
    pd = jc.phase_diagram(jnp.array(H), jnp.array(THETA), paper, chunk_size=4)
    np.testing.assert_allclose(float(grid.tH[1, 1]), float(pd.tH[0]), rtol=1e-12)


@pytest.mark.slow  # the thick-layer (multiple-shooting) program of phase_diagram
def test_phase_diagram_of_thick_layers_matches_pointwise_solves(paper):
    """Thin and thick layers in one batch, the thick ones on both sides of their threshold
    (theta_stop(200) = 20.0019 deg), in lanes of 3 evaluated in lock-step; then a batch
    mostly below theta_inf, thick layers among them."""
    H = jnp.array([200.0, 200.0, 1000.0, 40.0, 300.0, 5.0])
    theta = jnp.array([20.01, 20.0, 22.0, 22.5, 25.0, 22.0])
    pd = jc.phase_diagram(H, theta, paper, chunk_size=6, lanes=3)
    np.testing.assert_array_equal(np.asarray(pd.flowing), [1, 0, 1, 1, 1, 0])
    np.testing.assert_array_equal(np.asarray(pd.every_root_sought), H <= jc.Options().H_switch)
    for i in range(6):
        sol = jc.solve(float(H[i]), float(theta[i]), paper, throw=False)
        assert bool(sol.flowing) == bool(pd.flowing[i]), i
        if bool(sol.flowing):
            np.testing.assert_allclose(float(pd.tH[i]), float(sol.tH), rtol=1e-9)
    # below theta_inf (19.7906 deg): no state, decided without a scan; the continuation
    # from the flowing start at theta + 2 deg (solve) fails there too. The first group of
    # lanes is all below (not computed), the second holds a flowing thick layer beside two
    # points below, which compute a copy of it in lock-step and answer for themselves
    H = jnp.array([100.0, 400.0, 1000.0, 300.0, 5.0, 160.0])
    theta = jnp.array([19.5, 19.0, 18.5, 19.79, 19.0, 25.0])
    below = jc.phase_diagram(H, theta, paper, chunk_size=6, lanes=3)
    np.testing.assert_array_equal(np.asarray(below.flowing), [0, 0, 0, 0, 0, 1])
    np.testing.assert_array_equal(np.asarray(below.n_roots)[:5], 0)
    assert np.all(np.isnan(np.asarray(below.tH)[:5]))
    assert jc.result_names(below.result)[:5] == ["jammed"] * 5
    np.testing.assert_array_equal(np.asarray(below.every_root_sought), [1, 1, 1, 1, 1, 0])
    for i in (0, 1, 3):
        assert not bool(jc.solve(float(H[i]), float(theta[i]), paper, throw=False).flowing)
    sol = jc.solve(160.0, 25.0, paper, throw=False)
    np.testing.assert_allclose(float(below.tH[5]), float(sol.tH), rtol=1e-9)


# phase_diagram's own path (the roots visited from the largest down, the sign of the
# spectrum alone) over the region that fits explore: 4 points a draw, the 4-point program
# of the tests above; a new draw every run besides the named one
# (`JAXCHUTE_REGION_EXAMPLES` for more).
@region_settings(1)
@given(**FIT_REGION, seed=st.integers(0, 2**32 - 1))
# a draw of 2026-12-25 (theta_inf = 60.9 deg): the oracle's scan steps over the top pair
# of the fourth point (tH 0.361, 0.368), and the check of x against the oracle's F put a
# scan point on x itself, whose F (-4.7e-8) the scan's tolerance can turn positive
@example(
    a=0.3159512713086879,
    b=0.5883046299437658,
    beta=1.5,
    alpha0=0.20000027315697347,
    z0=0.08781508477717025,
    seed=176,
)
def test_phase_diagram_verdicts_over_the_region_that_fits_explore(a, b, beta, alpha0, z0, seed):
    """Each point's verdict with a good status is the oracle's, and a flowing point's tH
    is the largest stable root: the oracle's to 1e-9 where its 400-point scan finds it.
    Where that scan finds no stable root but jaxchute does (a top pair narrower than that
    scan's spacing, which jaxchute's refined scan brackets: 5 of 312 random points of this
    region on 2026-12-25, each confirmed so), the state is checked instead: a sign change
    of the oracle's F within 1e-7 of it, stable by the oracle's spectrum, above every root
    the oracle found.
    Any other status must say that the answer is incomplete."""
    par = dict(a=a, b=b, beta=beta, alpha0=alpha0, z0=z0)
    params = jc.Params(**par)
    theta_inf = float(jc.theta_inf(params))
    rng = np.random.default_rng(seed)
    H = np.exp(rng.uniform(math.log(2.0), math.log(40.0), 4))  # (thin: shared programs)
    theta = theta_inf + rng.uniform(0.02, 8.0, 4)
    if theta.max() >= 89.0:
        return
    pd = jc.phase_diagram(jnp.asarray(H), jnp.asarray(theta), params)
    names = jc.result_names(pd.result)
    for i in range(4):
        th = math.radians(theta[i])
        if names[i] not in ("successful", "jammed", "too_many_roots"):  # no verdict: say why
            assert names[i] in ("not_converged", "ill_conditioned"), names[i]
            continue
        found = oracle.roots(H[i], th, par, n=400)
        lam = np.array([oracle.leading_eigenvalue(r, H[i], th, par) for r in found])
        where = (H[i], theta[i], found, lam)
        if not bool(pd.flowing[i]):
            assert np.all(lam > -1e-6), where  # (the sign at 128 cells and at 400 nodes)
            continue
        x = float(pd.tH[i])
        assert np.all(lam[found > x * (1 + 1e-9)] > -1e-6), (x, where)  # none larger
        near = found[np.abs(found / x - 1) < 1e-6]
        if near.size:
            np.testing.assert_allclose(x, near[0], rtol=1e-9)
        else:  # a sign change of the oracle's F within 1e-7 of x, refined by its brentq
            # (the two ends alone: a scan point at x itself, where F is within the scan's
            # error of zero, may take the wrong sign, and brentq then raises)
            near = oracle.roots(H[i], th, par, n=2, lo=(1 - 1e-7) * x, hi=(1 + 1e-7) * x)
            assert near.size and abs(near[0] / x - 1) < 1e-8, (x, near, where)
        assert oracle.leading_eigenvalue(x, H[i], th, par) < 1e-6, (x, where)
