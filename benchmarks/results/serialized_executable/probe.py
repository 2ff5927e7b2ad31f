"""Can a stored program's compiled executable be kept on disk and loaded without lowering?
(`jax.experimental.serialize_executable`; a probe of 2026-12-25, not used by jaxchute.)

    PYTHONPATH=CHECKOUT python benchmarks/results/serialized_executable/probe.py

A warm process loads each stored program by lowering `jax.jit(exported.call)` (0.25-0.46 s
for theta_stop's) and compiling it, a persistent-cache hit (0.5-0.9 s): keeping the
executable itself would skip the lowering and the cache's key. Steps, each in a fresh
process: (1) `theta_stop(20.0)` and `theta_c()` with an empty cache (stores their
programs); then for each stored program (2) that program lowered and compiled (a cache
hit), serialised, deserialised and run in the same process; (3) compiled afresh with the
cache off, serialised to a file and run; (4) that file deserialised and run in a new
process (its exit status is printed).
"""

import os
import pathlib
import pickle
import subprocess
import sys
import tempfile
import time

import jax

jax.config.update("jax_enable_x64", True)


def _arguments(name, exported):
    """Real arguments of the stored program `name`: theta_stop at 20 grains (thin) or at
    theta_c's thicknesses, the chain from an anchor fold at 40 grains."""
    import jaxchute as jc

    jnp = jax.numpy
    if name == "theta_stop":
        shape = exported.in_avals[0].shape
        H = jnp.full(shape, 20.0) if shape == (1,) else jnp.array([250.0, 500.0, 1000.0])
        return jax.tree_util.tree_leaves((H, jc.Params()))
    chain = (jnp.array([0.0, 0.36]), 40.0, jnp.array([250.0, 500.0, 1000.0]), jc.Params())
    return jax.tree_util.tree_leaves(chain)


def _stored_program(path):
    from jaxchute import _programs

    exported, _ = _programs._load(path)
    leaves = _arguments(path.name.rsplit("-", 1)[0], exported)
    device = jax.sharding.make_single_device_sharding(jax.devices()[0])
    options = _programs.compiler_options()
    program = jax.jit(exported.call, in_shardings=device, compiler_options=options)
    specs = [jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=device) for a in exported.in_avals]
    return program, specs, leaves


def _run(compiled, leaves):
    import numpy as np

    return [np.asarray(x) for x in compiled(*leaves)]


def _same(a, b):
    import numpy as np

    return all(np.array_equal(x, y, equal_nan=x.dtype.kind == "f") for x, y in zip(a, b))


def step(n, cache, blob_path, path=None):
    from jax.experimental import serialize_executable as se

    import jaxchute as jc

    if n == 1:
        jc.enable_compilation_cache(cache)
        print(
            "step 1: stored theta_stop(20.0) =",
            jc.theta_stop(20.0),
            "and theta_c() =",
            jc.theta_c().theta_c_deg,
        )
        return
    if n == 2:
        jc.enable_compilation_cache(cache)
    program, specs, leaves = _stored_program(pathlib.Path(path))
    tag = f"step {n}, {pathlib.Path(path).name[:24]}"
    if n in (2, 3):
        t = time.perf_counter()
        lowered = program.lower(*specs)
        t_lower = time.perf_counter() - t
        t = time.perf_counter()
        compiled = lowered.compile()
        t_compile = time.perf_counter() - t
        first = _run(compiled, leaves)
        blob = se.serialize(compiled)
        t = time.perf_counter()
        loaded = se.deserialize_and_load(*blob)
        t_load = time.perf_counter() - t
        print(
            f"{tag}: lower {t_lower:.2f} s, compile {t_compile:.2f} s, "
            f"deserialize_and_load {t_load:.2f} s"
        )
        if n == 3:
            pickle.dump((blob, first), open(blob_path, "wb"))
            print(f"{tag}: serialised")
        try:
            same = _same(first, _run(loaded, leaves))
            print(f"{tag}: the deserialised executable ran in its process, same answer: {same}")
        except Exception as e:  # noqa: BLE001
            print(f"{tag}: the deserialised executable failed: {str(e)[:90]}")
        return
    blob, first = pickle.load(open(blob_path, "rb"))
    loaded = se.deserialize_and_load(*blob)
    same = _same(first, _run(loaded, leaves))
    print(f"{tag}: ran in a new process, same answer: {same}")


def main():
    with tempfile.TemporaryDirectory() as cache:
        blob = os.path.join(cache, "program.xla")
        _child(1, cache, blob, "")
        for path in sorted(pathlib.Path(cache, "programs").glob("*.jaxexport")):
            for n in (2, 3, 4):
                if not _child(n, cache, blob, str(path)):
                    break


def _child(n, cache, blob, path):
    p = subprocess.run(
        [sys.executable, __file__, str(n), cache, blob, path], capture_output=True, text=True
    )
    print(p.stdout.strip())
    if p.returncode:
        error = [line for line in p.stderr.strip().splitlines() if line.strip()][-1:]
        print(f"step {n}: exit status {p.returncode} {error[0][:120] if error else ''}")
    return p.returncode == 0


if __name__ == "__main__":
    if len(sys.argv) > 1:
        step(int(sys.argv[1]), *sys.argv[2:5])
    else:
        main()
