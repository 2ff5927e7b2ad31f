"""phase_diagram sharded over two (forced host) devices equals the single-device run (the
sharded, compiled part: the second look at jammed points runs on the host after it)."""

import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    import jaxchute as jc
    from jaxchute import _scan

    devices = jax.devices()
    assert len(devices) == 2, devices
    H = jnp.array([40.0, 5.0, 30.0, 11.0])
    th = jnp.array([22.5, 21.0, 24.0, 22.0])
    sharded = jc.phase_diagram(H, th, chunk_size=2, second_look=False)
    assert _scan.classify_chunk._cached._cache_size() == 2  # one executable per device: both used
    single = jc.phase_diagram(H, th, chunk_size=2, devices=devices[:1], second_look=False)
    assert _scan.classify_chunk._cached._cache_size() == 2  # device 0's executable reused
    np.testing.assert_array_equal(np.asarray(sharded.flowing), np.asarray(single.flowing))
    np.testing.assert_array_equal(np.asarray(sharded.n_roots), np.asarray(single.n_roots))
    np.testing.assert_array_equal(np.asarray(sharded.tH), np.asarray(single.tH))
    assert np.asarray(sharded.flowing).tolist() == [True, False, True, True]
    print("OK")
    """
)


@pytest.mark.slow  # a subprocess with two devices compiles its own programs (CI time)
def test_sharded_equals_unsharded():
    flags = os.environ.get("XLA_FLAGS", "")  # the suite's own (conftest.py), kept
    env = dict(os.environ, XLA_FLAGS=f"{flags} --xla_force_host_platform_device_count=2")
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=900
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("OK")
