import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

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
