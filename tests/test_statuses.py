"""Every status of `jc.RESULTS` produced by a real input, and the `throw=True` errors.

`invalid_input` inside jit is in test_inputs.py (concrete bad values raise `ValueError`
before any compilation there too); `beyond_range` in test_threshold.py (`hstop_curve`
between theta_inf and theta_c) and, for h_stop, in test_fold_curve.py (`-m slow`)."""

import numpy as np
import oracle
import pytest

import jaxchute as jc
from jaxchute import _missed_states

# Found by a random search over parameters (a, b in decades around the paper's, beta in
# [1, 3], H in [50, 80], theta in [15, 60] deg): the stable root's dF/dlog tH is 1.3e12,
# far beyond `Options.max_slope` = 1e6. Single shooting cannot resolve this layer.
STEEP = jc.Params(a=0.68450018, b=0.58247782, beta=1.41495526, alpha0=0.06641081, z0=1.20794504)
STEEP_H, STEEP_THETA = 77.8882468728196, 54.3066123003619

# Too few integrator steps for a layer of H = 40 (the integrations fail), enough for one of
# H = 2; one Newton iteration, too few for any root.
STARVED = jc.Options(max_steps=64, newton_iters=1)


def test_successful_and_jammed(fig2_solutions, paper):
    assert fig2_solutions[22.5].result == jc.RESULTS.successful
    assert bool(fig2_solutions[22.5].flowing)
    jammed = jc.solve(5.0, 22.0, paper)
    assert jammed.result == jc.RESULTS.jammed and not bool(jammed.flowing)
    assert np.isnan(float(jammed.tH))


def test_ill_conditioned_single_shooting_is_flagged_and_raises():
    states = jc.flowing_states(STEEP_H, STEEP_THETA, STEEP, throw=False)
    assert states.result == jc.RESULTS.ill_conditioned
    stable = np.asarray(states.stable)
    assert stable.sum() == 1
    assert abs(float(states.slope[np.argmax(stable)])) > jc.Options().max_slope
    with pytest.raises(RuntimeError, match="solve: single shooting is ill-conditioned"):
        jc.solve(STEEP_H, STEEP_THETA, STEEP)
    with pytest.raises(RuntimeError, match="pass throw=False to get the status"):
        jc.flowing_states(STEEP_H, STEEP_THETA, STEEP)


# slow (13-20 s of a worker in CI: the census compiled again for STARVED; kept out for
# margin: on 2026-12-25 `.ci/run` took 5 min 22 s with it and 5 min 21 s without it right
# after, 4 min 40 s without it a quarter of an hour before: the machine's drift is larger
# than the test, and the margin to 6 minutes is under a minute in a slow hour). No input at
# the default options was found that exhausts the integrator's steps (H 0.5-79, theta
# 1-89.9 deg, each parameter pushed a decade), so this is the only real input that
# produces `integration_failed`. `not_converged` is produced in CI by test_second_look.py
# and test_threshold_curve.py, the raise path by the tests of `ill_conditioned` above and
# of `jammed` (never raised) in test_second_look.py.
@pytest.mark.slow
@pytest.mark.parametrize(
    "H,theta,status",
    [(40.0, 22.5, jc.RESULTS.integration_failed), (2.0, 40.0, jc.RESULTS.not_converged)],
)
def test_failed_integration_and_newton_are_flagged_and_raise(H, theta, status):
    states = jc.flowing_states(H, theta, options=STARVED, throw=False)
    assert states.result == status
    assert int(states.n_roots) == 0  # no root reported from a failed search
    assert np.all(np.isnan(np.asarray(states.tH)))
    message = jc.RESULTS[status]
    with pytest.raises(RuntimeError, match="flowing_states: " + message[:20]):
        jc.flowing_states(H, theta, options=STARVED)


# Ten steady states (found by the random invariants of test_hard_cases): more than the
# default max_roots = 8. The stable state is the largest root, tH = 1.44353836.
CROWDED_PAR = dict(
    a=2.0523278142660346,
    b=0.22225333695739885,
    beta=2.464721674651209,
    alpha0=0.12434645507412735,
    z0=0.502661843074394,
)
CROWDED = jc.Params(**CROWDED_PAR)
CROWDED_H, CROWDED_THETA = 48.05182573593927, 27.387017955127572


def test_more_roots_than_max_roots_keeps_the_largest_and_says_so():
    states = jc.flowing_states(CROWDED_H, CROWDED_THETA, CROWDED, throw=False)
    assert states.result == jc.RESULTS.too_many_roots
    assert int(states.n_roots) == 8
    tH = np.asarray(states.tH)
    th = np.deg2rad(CROWDED_THETA)
    expected = oracle.roots(CROWDED_H, th, CROWDED_PAR)  # its scan misses a narrow pair
    assert len(expected) == 8
    # the two smallest are dropped, the six others reported, and the largest is stable
    for r in expected[2:]:
        assert np.min(np.abs(tH / r - 1)) < 1e-8, r
    assert tH[0] > 2 * expected[1]
    assert np.asarray(states.stable).tolist() == [False] * 7 + [True]
    assert oracle.leading_eigenvalue(tH[-1], CROWDED_H, th, CROWDED_PAR, n=200) < 0
    with pytest.raises(RuntimeError, match="more steady states than `max_roots`"):
        jc.flowing_states(CROWDED_H, CROWDED_THETA, CROWDED)
    # a phase-diagram point needs only the stable state: found among the largest, flowing
    pd = jc.phase_diagram(
        np.array([CROWDED_H, 40.0, 5.0, 40.0]),
        np.array([CROWDED_THETA, 22.5, 22.0, 26.5]),
        CROWDED,
    )
    assert bool(pd.flowing[0]) and jc.result_messages(pd.result)[0] == "converged"
    np.testing.assert_allclose(float(pd.tH[0]), tH[-1], rtol=1e-10)
    assert int(pd.n_roots[0]) == 10


# z0 = 1e-5: the oracle's trial steps past p + t = 0 give NaN (numpy warns), which its
# integrator's step control rejects
@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_jammed_point_with_unstable_roots_visits_every_root():
    """z0 = 1e-5: at (60, 40 deg) five steady states, none stable. A phase-diagram point
    visits its roots from the largest down until one is stable: here all five, then jammed
    (a loop that once ran on past the last root). The verdict survives the second look:
    theta_stop(60) is 19.88 deg, but the stable branch born there, followed to 40 deg, is
    unstable (its state is one of the five)."""
    p = jc.Params(z0=1e-5)
    H, theta = np.array([60.0, 40.0, 5.0, 40.0]), np.array([40.0, 22.5, 22.0, 26.5])
    pd = jc.phase_diagram(H, theta, p)  # 4 points: the program of test_scan
    par = dict(oracle.PAPER, z0=1e-5)
    for i in range(4):  # the verdict and the root count against the oracle's own census
        th = np.deg2rad(theta[i])
        roots = oracle.roots(H[i], th, par)
        spectra = [oracle.leading_eigenvalue(x, H[i], th, par, n=200) for x in roots]
        assert bool(pd.flowing[i]) == bool(np.min(spectra) < 0), i
        assert int(pd.n_roots[i]) == len(roots), i
    states = jc.flowing_states(60.0, 40.0, p, throw=False)
    assert int(states.n_roots) == 5 and states.result == jc.RESULTS.jammed
    # the least unstable of the five, by the oracle's own spectrum
    x = float(states.tH[int(np.argmin(np.asarray(states.max_eigenvalue[:5])))])
    assert oracle.leading_eigenvalue(x, 60.0, np.deg2rad(40.0), par, n=200) > 0
    thr = jc.theta_stop(60.0, p, full_output=True)
    tH, lam, followed = _missed_states._along_branch(thr, 60.0, 40.0, p, jc.Options())
    assert followed and lam > 0
    assert np.min(np.abs(np.asarray(states.tH[:5]) / tH - 1)) < 1e-9
    assert np.asarray(pd.flowing).tolist() == [False, False, True, False]
