"""Batched phase-diagram scans: equal to pointwise solves, and sharded equal to unsharded."""

import json
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import jaxchute as jc
import numpy as np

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
    grid = jc.phase_diagram(jnp.array([[5.0], [40.0]]), jnp.array([21.0, 22.5]), paper,
                            chunk_size=4)
    assert grid.flowing.shape == (2, 2)
    np.testing.assert_array_equal(np.asarray(grid.flowing), [[False, False], [True, True]])


def test_sharded_equals_unsharded(paper):
    """Two forced host devices in a subprocess: the batch is sharded; results must agree."""
    code = textwrap.dedent(
        f"""
        import json, jax
        jax.config.update("jax_enable_x64", True)
        import jax.numpy as jnp, jaxchute as jc
        assert jax.device_count() == 2, jax.devices()
        pd = jc.phase_diagram(jnp.array({H}), jnp.array({THETA}), chunk_size=4)
        print(json.dumps({{"flowing": [bool(x) for x in pd.flowing],
                          "tH": [float(x) for x in pd.tH],
                          "n_roots": [int(x) for x in pd.n_roots]}}))
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=900)
    sharded = json.loads(out.stdout.strip().splitlines()[-1])
    pd = jc.phase_diagram(jnp.array(H), jnp.array(THETA), paper, chunk_size=4)
    np.testing.assert_array_equal(sharded["flowing"], np.asarray(pd.flowing))
    np.testing.assert_array_equal(sharded["n_roots"], np.asarray(pd.n_roots))
    np.testing.assert_allclose(sharded["tH"], np.asarray(pd.tH), rtol=1e-10)
