"""Batched phase-diagram scans: equal to pointwise solves, broadcasting, padding."""

import jax.numpy as jnp
import numpy as np
import oracle
import pytest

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
    (theta_stop(200) = 20.0019 deg), in lanes of 3 evaluated in lock-step."""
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
