"""Compilation is paid once per machine: a second fresh process compiles nothing.

Each run is a fresh Python process that switches the persistent cache on with
`jaxchute.enable_compilation_cache` and calls every public entry point; JAX's own monitoring
events count the compilations: each `/jax/core/compile/backend_compile_duration` (a request
to compile) that is not a `/jax/compilation_cache/cache_hits` (the executable was read from
the persistent cache) is one. The cache directory is the test run's
shared one, so programs the other tests compiled are reused.
"""

import json
import os
import random
import subprocess
import sys
import textwrap

from conftest import CACHE

SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import jaxchute as jc
    jc.enable_compilation_cache(sys.argv[1])
    compiles = []  # +1 per backend compilation request, -1 per persistent-cache hit
    def listener(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(1)
    def hits(event, **kwargs):
        if event == "/jax/compilation_cache/cache_hits":
            compiles.append(-1)
    jax.monitoring.register_event_duration_secs_listener(listener)
    jax.monitoring.register_event_listener(hits)
    out = {}
    nonce = float(sys.argv[2])
    def run(name, f):
        before = sum(compiles)
        value = jax.block_until_ready(f())
        out[name] = sum(compiles) - before
        return value
    # a program no earlier process compiled: shows that the count sees compilations
    run("probe", lambda: jax.jit(lambda x: x * nonce + 1.0)(2.0))
    run("solve", lambda: jc.solve(40.0, 22.5).tH)
    run("flowing_states", lambda: jc.flowing_states(40.0, 22.5).tH)
    run("h_stop", lambda: jc.h_stop(22.0))
    run("grad h_stop", lambda: jax.grad(jc.h_stop)(22.0))
    run("theta_stop", lambda: jc.theta_stop(20.0))
    run("hstop_curve", lambda: jc.hstop_curve([30.0, 22.0, 21.0, 19.0]))
    run("phase_diagram", lambda: jc.phase_diagram([20.0, 30.0], [22.0, 23.0]).flowing)
    print(json.dumps(out))
    """
)


def _run(nonce):
    env = dict(os.environ, JAX_ENABLE_X64="1")
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, CACHE, repr(nonce)],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_second_process_compiles_nothing():
    nonce = 1.0 + random.random()
    first = _run(nonce)
    second = _run(nonce)
    assert first["probe"] >= 1, first
    assert set(second) == set(first)
    assert all(n == 0 for n in second.values()), second


def test_stored_program_equals_traced_and_is_keyed_by_options(paper):
    """A stored program gives the traced program's answer, and other static options get
    another stored program (never the first one's answer)."""
    import jax.numpy as jnp
    import numpy as np

    import jaxchute as jc
    from jaxchute import _programs, _states

    args = (jnp.asarray(1.68), jnp.asarray(40.0), jnp.asarray(22.5), paper)
    loose = jc.Options(rtol=1e-6, atol=1e-8)
    stored = jc.profiles(*args, n_points=11)
    stored_loose = jc.profiles(*args, n_points=11, options=loose)
    traced = _states._profiles_jit(*args, jc.Options(), 11, True)
    keys = [k for k in _programs._loaded]
    assert len(keys) >= 2  # the store was used, once per configuration
    # the stored programs are compiled with other XLA options on CPU
    # (`_programs.compiler_options`): equal to rounding, not bitwise
    np.testing.assert_allclose(np.asarray(stored.t), np.asarray(traced.t), rtol=1e-13, atol=0)
    assert not np.array_equal(np.asarray(stored.t), np.asarray(stored_loose.t))
    np.testing.assert_allclose(np.asarray(stored_loose.t), np.asarray(stored.t), rtol=1e-4)
