"""Compilation is paid once per machine: a fresh process compiles nothing.

The test's own process calls every public entry point (`entry_points.CALLS`), which leaves
each program in the run's shared persistent cache (compiled here, or by the other tests
before). A fresh Python process then switches the cache on with
`jaxchute.enable_compilation_cache` and calls them again; JAX's own monitoring events count
its compilations: each `/jax/core/compile/backend_compile_duration` (a request to compile)
that is not a `/jax/compilation_cache/cache_hits` (the executable was read from the
persistent cache) is one. A probe program no process compiled before shows that the count
sees compilations.
"""

import json
import os
import random
import re
import subprocess
import sys
import textwrap

import jax.numpy as jnp
from conftest import CACHE
from entry_points import CALLS

SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import jaxchute as jc
    jc.enable_compilation_cache(sys.argv[1])
    sys.path.insert(0, sys.argv[3])
    from entry_points import CALLS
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
        jax.block_until_ready(f())
        out[name] = sum(compiles) - before
    # a program no earlier process compiled: shows that the count sees compilations
    run("probe", lambda: jax.jit(lambda x: x * nonce + 1.0)(2.0))
    for name, f in CALLS.items():
        run(name, f)
    print(json.dumps(out))
    """
)


def _run(nonce):
    env = dict(os.environ, JAX_ENABLE_X64="1")
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, CACHE, repr(nonce), os.path.dirname(__file__)],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_fresh_process_compiles_nothing():
    import jax

    for f in CALLS.values():  # here: every program is then in the shared cache
        jax.block_until_ready(f())
    out = _run(1.0 + random.random())
    assert out["probe"] >= 1, out
    assert set(out) == {"probe", *CALLS}
    assert all(out[name] == 0 for name in CALLS), out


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


def _host_kernels(serialized: bytes) -> set:
    """The names of host-only kernels in a serialized exported program: LAPACK's
    non-symmetric eigensolver `geev` and host callbacks. Read from the bytes: the MLIR
    bytecode keeps a custom call's target as a plain string (no deserialisation and no
    text of the module, ~0.5 s a large program)."""
    return set(re.findall(rb"\w*(?:geev|callback)\w*", serialized))


def test_no_stored_program_needs_the_host():
    """No program of an entry point calls a kernel that only the host has: no
    non-symmetric eigensolver (LAPACK's `geev`, which JAX runs on the CPU even on a GPU:
    stability comes from `_spectral_abscissa` instead) and no host callback. Read from
    every program the run stored (CPU's: the other backends' LAPACK calls are their own
    solvers, and `geev` is the one JAX has no accelerator kernel for); a program that
    does call `eigvals` shows that the check sees it."""
    import pathlib
    import pickle

    import jax
    import jax.numpy as jnp

    spec = jax.ShapeDtypeStruct((3, 3), jnp.float64)
    eig = jax.export.export(jax.jit(jnp.linalg.eigvals))(spec)
    assert _host_kernels(bytes(eig.serialize())) == {b"lapack_dgeev_ffi"}
    for f in CALLS.values():
        jax.block_until_ready(f())
    paths = sorted(pathlib.Path(CACHE, "programs").glob("*.jaxexport"))
    names = {p.name.rsplit("-", 1)[0] for p in paths}
    # (`solve` is the programs of `flowing_states` and `profiles`; `grad h_stop` is h_stop's
    # and the derivatives at its fold, `h_stop-tangent`)
    expected = {"flowing_states", "profiles", "h_stop", "h_stop-tangent", "theta_stop"}
    expected |= {"phase_diagram"}
    assert expected <= names
    for path in paths:
        program = bytes(pickle.loads(path.read_bytes())["program"])
        assert not _host_kernels(program), (path.name, _host_kernels(program))


def _probe_program(x, scale):
    return jnp.sin(x) * scale + 0.123


def _compiled_names():
    """A list that from now on receives the name of every program XLA compiles."""
    import jax

    names = []

    def listener(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            names.append(kwargs.get("fun_name"))

    jax.monitoring.register_event_duration_secs_listener(listener)
    return names


def test_a_stored_program_is_not_compiled_again_under_grad():
    """`run_differentiable`'s derivative rule runs stored programs with concrete values
    while JAX linearises the user's `jax.grad`. There, a jitted call would be split and its
    known part compiled as a new program (the value's program of `h_stop` compiled twice
    in a process that took a value and then a gradient); `_programs` runs it outside the
    transformation instead. A stored program called first outside, then inside such a
    rule, is compiled once (the small eager products of the rule are compiled; they are
    not what is checked)."""
    import jax

    from jaxchute import _programs

    names = _compiled_names()
    jitted = jax.jit(_probe_program, static_argnums=1)
    # a static value no other run used: a program of its own
    static = (1.0 + random.random(),)

    x = jnp.asarray(0.5)  # concrete (made inside the rule, it would be JAX's tracer)

    def probe():
        return _programs.run("probe", _probe_program, jitted, (x,), static)

    first = probe()  # stored and compiled here

    @jax.custom_jvp
    def g(x):
        return x

    @g.defjvp
    def g_jvp(primals, tangents):
        y = probe()
        return primals[0] * y, tangents[0] * y

    names.clear()
    grad = jax.grad(g)(1.0)
    assert float(grad) == float(first)
    # neither the stored program compiled again (without `_outside_transformations`, it
    # is: checked) nor the traced fallback run instead
    assert not {"jit(call)", "jit(_probe_program)"} & set(names), names


def test_a_prefetched_program_compiles_once_and_serves_every_weak_type():
    """`programs.prefetch` starts a stored program's compilation from arguments of the
    right shapes alone and returns its output's shapes; the later call with other values
    (a Python float, weakly typed, where the prefetch had a float64 array) runs that same
    executable, compiled once, and gives the traced answer."""
    import jax
    import numpy as np

    from jaxchute import _programs

    names = _compiled_names()
    jitted = jax.jit(_probe_program, static_argnums=1)
    static = (2.0 + random.random(),)  # a program of its own
    like = _programs.prefetch("probe", _probe_program, (np.zeros(()),), static)
    assert (like.shape, like.dtype) == ((), np.float64)
    out = _programs.run("probe", _probe_program, jitted, (jnp.asarray(0.5),), static)
    out_weak = _programs.run("probe", _probe_program, jitted, (0.5,), static)
    out_other = _programs.run("probe", _probe_program, jitted, (np.float64(2.0),), static)
    assert names.count("jit(call)") == 1, names  # one executable for the three calls
    assert float(out) == float(out_weak) == float(jitted(0.5, *static))
    np.testing.assert_allclose(float(out_other), np.sin(2.0) * static[0] + 0.123, rtol=1e-15)
