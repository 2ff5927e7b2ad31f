import os
import shutil
import tempfile
from importlib.metadata import PackageNotFoundError, version

_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "")
_CORES = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
_pinned = {"on": False}


def _set_affinity(cores):
    for thread in os.listdir("/proc/self/task"):  # every thread, execnet's included
        try:
            os.sched_setaffinity(int(thread), cores)
        except OSError:
            pass


def _pin_worker_to_its_own_core():
    """Each xdist worker on a core of its own (gw0 on the first, gw1 on the second...),
    set before jax starts its threads, which inherit it. XLA's CPU runtime hands the small
    steps of this solver's loops between its threads; with two workers' threads spread
    over the same two cores every hand-off waits for the other process's time slice: on
    the 2-core CI machine a warm thick h_stop test ran in 17 s beside another worker's
    compilation, 4.4 s alone, and 5.8 s pinned beside the same compilation pinned. Once
    another worker has finished, the rest of the run gets every core back
    (`pytest_runtest_setup`)."""
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if not _WORKER.startswith("gw") or not _CORES or count > len(_CORES) or count < 2:
        return
    _set_affinity({_CORES[int(_WORKER[2:]) % len(_CORES)]})
    _pinned["on"] = True


_pin_worker_to_its_own_core()


# The XLA option that jaxchute's stored programs are compiled with on CPU
# (`_programs.compiler_options`: ~30 % less compilation), for the programs the tests trace
# themselves (under their own jit, vmap or grad) too. Set before jax starts its backend;
# the jaxlib 0.11+ XLA has no such flag (and would refuse it).
def _jaxlib_version():
    try:
        return tuple(int(x) for x in version("jaxlib").split(".")[:2])
    except (PackageNotFoundError, ValueError):  # not installed as a distribution: no flag
        return (1 << 30,)


if _jaxlib_version() < (0, 11):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false"
    ).strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
# One persistent compilation cache per test run, shared by its xdist workers: the controller
# creates it and the workers, spawned later, inherit the variable. A program compiled by one
# worker is loaded, not recompiled, by the other. Fresh for every run (timings do not depend
# on earlier runs) and removed at the end, unless JAXCHUTE_TEST_CACHE was set by the user.
_OWNER = "JAXCHUTE_TEST_CACHE" not in os.environ
if _OWNER:
    os.environ["JAXCHUTE_TEST_CACHE"] = tempfile.mkdtemp(prefix="jaxchute-test-cache-")
CACHE = os.environ["JAXCHUTE_TEST_CACHE"]
# where each worker says it has finished (the pinned ones left then take every core)
if "JAXCHUTE_TEST_WORKERS" not in os.environ:
    os.environ["JAXCHUTE_TEST_WORKERS"] = tempfile.mkdtemp(prefix="jaxchute-test-workers-")
FINISHED = os.environ["JAXCHUTE_TEST_WORKERS"]

import pytest  # noqa: E402

import jaxchute as jc  # noqa: E402

# compiled and traced programs shared by the workers (and by the subprocesses of the tests)
jc.enable_compilation_cache(CACHE)


def _with_runtime_type_checks(module):
    """Every public function of jaxchute wrapped in jaxtyping's runtime checks (beartype):
    each call of a test, of the CLI or of a user-level composition (`jax.grad(jc.h_stop)`,
    `jax.vmap(jc.solve)`) checks the arguments and results against the signature, array
    shapes and dtypes included. Internal calls inside the package are not wrapped."""
    import inspect

    from beartype import beartype
    from jaxtyping import jaxtyped

    for name in dir(module):
        f = getattr(module, name)
        if not name.startswith("_") and inspect.isfunction(f):
            setattr(module, name, jaxtyped(typechecker=beartype)(f))


_with_runtime_type_checks(jc)

PAPER = jc.Params()


@pytest.fixture(scope="session")
def paper():
    return PAPER


@pytest.fixture(scope="session")
def fig2_solutions():
    """The stable states at the paper's Fig. 2 angles, H = 40 (computed once per session)."""
    angles = (20.55, 20.90, 21.50, 22.50, 24.50, 26.50)
    return {th: jc.solve(40.0, th, PAPER) for th in angles}


# The order in which xdist hands whole files (`--dist loadfile --no-loadscope-reorder`) to
# whichever worker is free: the longest first, so that the two workers finish together, and
# so that a program two files need is compiled by one worker before the other needs it
# (each worker then loads it from the shared cache instead of compiling a copy at the same
# moment). Measured with `benchmarks/compile_times.py` on 2026-12-23 (pinned workers, fresh
# cache): test_fit.py alone is about 130 s on one worker (its fit compiles the fold, step
# and theta_c chain programs), while the other runs test_states.py (compiles theta_stop's
# program at its jammed point: test_fit.py's theta_stop tests come last in their file),
# test_hard_cases.py, then test_threshold.py (compiles h_stop's program, which
# test_fold_curve.py on the first worker needs about 140 s in) and test_thick_layers.py.
# The fresh-process compilation test last, when the other tests have filled the cache and
# it compiles only the rest.
_ORDER = (
    "test_fit.py",
    "test_states.py",
    "test_hard_cases.py",
    "test_threshold.py",
    "test_thick_layers.py",
)


def pytest_collection_modifyitems(items):
    """Files in `_ORDER`, then the others, then test_compilation_cache.py (a stable sort:
    tests keep their order within a file)."""

    def rank(item):
        name = item.fspath.basename
        if name == "test_compilation_cache.py":
            return len(_ORDER) + 1
        return _ORDER.index(name) if name in _ORDER else len(_ORDER)

    items.sort(key=rank)


def pytest_runtest_setup(item):
    """A pinned worker takes every core once another worker has finished (the run's tail:
    one file left, say, on one worker)."""
    if _pinned["on"] and os.listdir(FINISHED):
        _set_affinity(set(_CORES))
        _pinned["on"] = False


def pytest_sessionfinish(session):
    from jaxchute import _programs

    _programs.wait_for_compilations()  # (a prefetched program's, into the cache removed below)
    if hasattr(session.config, "workerinput"):
        open(os.path.join(FINISHED, _WORKER), "w").close()
    else:  # the controller, after every worker
        shutil.rmtree(FINISHED, ignore_errors=True)
        if _OWNER:
            shutil.rmtree(CACHE, ignore_errors=True)
