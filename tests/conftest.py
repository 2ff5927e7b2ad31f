import os
import shutil
import tempfile

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
# One persistent compilation cache for the whole run, shared by the xdist workers: a program
# compiled by one worker (solve, flowing_states, ...) is loaded, not recompiled, by the other.
jax.config.update(
    "jax_compilation_cache_dir",
    os.environ.get(
        "JAXCHUTE_TEST_CACHE", os.path.join(tempfile.gettempdir(), "jaxchute-jax-cache")
    ),
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

import pytest  # noqa: E402

import jaxchute as jc  # noqa: E402

PAPER = jc.Params()


@pytest.fixture(scope="session")
def paper():
    return PAPER


@pytest.fixture(scope="session")
def fig2_solutions():
    """The stable states at the paper's Fig. 2 angles, H = 40 (computed once per session)."""
    angles = (20.55, 20.90, 21.50, 22.50, 24.50, 26.50)
    return {th: jc.solve(40.0, th, PAPER) for th in angles}


def pytest_sessionfinish(session):
    if not hasattr(session.config, "workerinput"):  # the controller, after every worker
        shutil.rmtree(CACHE, ignore_errors=True)
