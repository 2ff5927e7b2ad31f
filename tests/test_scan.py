"""Batched phase-diagram scans: equal to pointwise solves, broadcasting, padding."""

import jax.numpy as jnp
import numpy as np
import oracle

import jaxchute as jc

H = [40.0, 5.0, 40.0, 11.0, 40.0]
THETA = [22.5, 21.0, 20.55, 22.0, 26.5]


def test_phase_diagram_matches_pointwise_and_broadcasts(fig2_solutions, paper):
    pd = jc.phase_diagram(jnp.array(H), jnp.array(THETA), paper, chunk_size=4)
    assert pd.flowing.shape == (5,)
    expected_flowing = [True, False, True, True, True]
    np.testing.assert_array_equal(np.asarray(pd.flowing), expected_flowing)
    for i, th in ((0, 22.5), (2, 20.55), (4, 26.5)):
        sol = fig2_solutions[th]
        np.testing.assert_allclose(float(pd.tH[i]), float(sol.tH), rtol=1e-10)
        assert int(pd.n_roots[i]) == int(sol.states.n_roots)
    assert np.isnan(float(pd.tH[1])) and int(pd.n_roots[1]) == 0
    assert jc.result_messages(pd.result)[1] == jc.RESULTS[jc.RESULTS.jammed]
    # broadcasting: a column of H against a row of angles
    # the oracle's upper root of the top pair (none where jammed)
    for i in (0, 3):
        tH = oracle.roots(H[i], np.deg2rad(THETA[i]), n=200)[-1]
        np.testing.assert_allclose(float(pd.tH[i]), tH, rtol=1e-10)
    assert len(oracle.roots(H[1], np.deg2rad(THETA[1]), n=200)) == 0
    grid = jc.phase_diagram(
        jnp.array([[5.0], [40.0]]), jnp.array([21.0, 22.5]), paper, chunk_size=4
    )
    assert grid.flowing.shape == (2, 2)
    np.testing.assert_array_equal(np.asarray(grid.flowing), [[False, False], [True, True]])
