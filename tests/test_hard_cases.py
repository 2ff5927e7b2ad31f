"""Hard cases: a matrix of thicknesses, angles and parameters, each checked against an
independent answer (a dense scipy scan of the shooting residual, a scipy fold, the bulk
bound) or an invariant; and property-based tests over random valid parameter sets.

The matrix runs through the concrete `flowing_states`: the default program, compiled once
per test run."""

import math
import os

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from fit_region import FIT_REGION, region_settings
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

import jaxchute as jc
from jaxchute import _states

DEFAULT = dict(a=1.3, b=0.111, beta=1.5, alpha0=0.05, z0=0.5)

# (label, H, theta_deg, parameter overrides): single-shooting thicknesses (thick layers are
# in test_thick_layers.py)
MATRIX = [
    ("H=0.5", 0.5, 30.0, {}),
    ("H=2 steep", 2.0, 60.0, {}),
    ("theta=1", 20.0, 1.0, {}),
    ("theta=10", 20.0, 10.0, {}),
    ("theta=60", 20.0, 60.0, {}),
    ("theta=89", 20.0, 89.0, {}),
    ("just above theta_inf", 40.0, 19.80, {}),
    ("just above theta_c", 40.0, 20.01, {}),
    ("beta=1", 20.0, 25.0, {"beta": 1.0}),
    ("beta=1.25", 20.0, 25.0, {"beta": 1.25}),
    ("beta=1.75", 20.0, 25.0, {"beta": 1.75}),
    ("beta=2.5", 20.0, 25.0, {"beta": 2.5}),
    ("beta=4", 20.0, 25.0, {"beta": 4.0}),
    ("alpha0=1e-3", 20.0, 25.0, {"alpha0": 1e-3}),
    ("alpha0=0.01", 20.0, 25.0, {"alpha0": 0.01}),
    ("alpha0=0.3", 20.0, 25.0, {"alpha0": 0.3}),
    ("z0=0.01", 20.0, 25.0, {"z0": 0.01}),
    ("z0=2", 20.0, 25.0, {"z0": 2.0}),
    ("a*10", 20.0, 10.0, {"a": 13.0}),
    ("a/10", 20.0, 50.0, {"a": 0.13}),
    ("b*10", 20.0, 50.0, {"b": 1.11}),
    ("b/10", 20.0, 10.0, {"b": 0.0111}),
    ("six roots", 40.0, 26.5, {}),
    ("four roots", 40.0, 22.5, {}),
]


@pytest.fixture(scope="module")
def matrix_states():
    """Every case by the concrete `flowing_states`, stacked as one batch: its stored default
    program, which the other tests compile too (a batch of its own under `vmap` cost a
    15-20 s compilation; invalid lanes in a batch: test_states.py's vmap test). The scan's
    verdict, as under `vmap`: the second look at a jammed verdict is switched off here (it
    is test_second_look.py's; at beta = 1, where no fold exists, it tries every fallback)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(_states, "_second_look", lambda states, *args: (states, None))
        out = [
            jc.flowing_states(H, th, jc.Params(**{**DEFAULT, **over}), throw=False)
            for _, H, th, over in MATRIX
        ]
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *out)


@pytest.mark.parametrize("i", range(len(MATRIX)), ids=[c[0] for c in MATRIX])
def test_matrix_against_dense_scipy_scan(i, matrix_states):
    label, H, theta, over = MATRIX[i]
    par = {**DEFAULT, **over}
    s = jax.tree_util.tree_map(lambda a: a[i], matrix_states)
    assert s.result in (jc.RESULTS.successful, jc.RESULTS.jammed), label
    expected = oracle.roots(H, np.deg2rad(theta), par, n=400)
    n = int(s.n_roots)
    assert n == len(expected), (label, np.asarray(s.tH[:n]), expected)  # none missed or extra
    # shooting tolerance rtol 1e-10: every root within 1e-9 of the oracle's
    np.testing.assert_allclose(np.asarray(s.tH[:n]), expected, rtol=1e-9, err_msg=label)
    assert np.all(np.isnan(np.asarray(s.tH[n:])))
    # never more than one stable state; flowing iff one exists
    assert int(jnp.sum(s.stable)) <= 1, label
    # no layer flows below the bulk bound
    if theta < float(jc.theta_inf(jc.Params(**{**DEFAULT, **over}))):
        assert not bool(jnp.any(s.stable)), label


def test_matrix_special_cases(matrix_states):
    by = {
        c[0]: jax.tree_util.tree_map(lambda a, i=i: a[i], matrix_states)
        for i, c in enumerate(MATRIX)
    }
    assert int(by["six roots"].n_roots) == 6 and float(by["six roots"].tH[0]) < 1e-4
    assert int(by["four roots"].n_roots) == 4
    for label in ("theta=1", "theta=10", "just above theta_inf", "just above theta_c", "H=0.5"):
        assert by[label].result == jc.RESULTS.jammed, label


@pytest.fixture(scope="module")
def fold_22():
    """H_stop(22 deg) by the oracle, from scratch."""
    return oracle.h_stop(np.deg2rad(22.0))


@pytest.mark.parametrize("side", [-1, 1])
def test_a_hair_either_side_of_the_fold(side, fold_22):
    tH_fold, H_fold = fold_22
    H = H_fold * (1 + side * 1e-6)
    s = jc.flowing_states(H, 22.0, jc.Params())
    tH = np.asarray(s.tH)
    near = np.abs(np.log(tH / tH_fold)) < 0.05  # NaN padding compares False
    if side > 0:  # a narrow pair just born: both roots found, either side of the fold's tH
        assert int(near.sum()) == 2 and bool(s.every_root_sought)
        lower, upper = np.sort(tH[near])
        assert lower < tH_fold < upper
        stable = np.asarray(s.stable)
        assert int(stable.sum()) == 1 and tH[stable][0] == upper  # the upper root is stable
    else:
        assert s.result == jc.RESULTS.jammed
        assert not bool(jnp.any(s.stable)) and int(near.sum()) == 0


def test_a_pair_narrower_than_the_scan_is_found_at_its_hump_top(fold_22):
    """1e-8 above the fold the pair is 2e-4 wide in log tH, inside one interval of the
    refined scan (1.2e-3): the scan sees no sign change, only F dipping towards zero. The
    extremum of F there (`_brackets.hump_iteration`) crosses zero: both roots are found, and the
    count is complete, in `flowing_states` and in `phase_diagram`."""
    tH_fold, H_fold = fold_22
    H = H_fold * (1 + 1e-8)
    u = np.log(tH_fold)
    pair = oracle.pair_at_hump(H, np.deg2rad(22.0), oracle.PAPER, u - 2e-3, u + 2e-3)
    s = jc.flowing_states(H, 22.0, jc.Params())
    assert s.result == jc.RESULTS.successful and bool(s.every_root_sought)
    tH, stable = np.asarray(s.tH), np.asarray(s.stable)
    near = np.abs(np.log(tH / tH_fold)) < 0.01  # NaN padding compares False
    assert int(near.sum()) == 2 and int(stable.sum()) == 1
    # Roots 1e-4 from a fold are ill-conditioned: |dF/dlog tH| = 2.1e-4 there, so the two
    # integrators' F, 7e-13 apart at the hump top, put them 3.4e-9 from the oracle's
    # (measured; equal and opposite), against 1.2e-4 between the two roots
    np.testing.assert_allclose(tH[near], pair, rtol=3e-8)
    assert tH[stable][0] == tH[near][1]  # the upper root of the pair is the stable state
    # 4 thin points: the compiled program of test_scan's phase diagram
    pd = jc.phase_diagram(jnp.asarray([H, 40.0, 5.0, 11.0]), jnp.asarray([22.0, 22.5, 21.0, 22.0]))
    assert bool(pd.flowing[0]) and int(pd.n_roots[0]) == int(s.n_roots)
    # the same root by two programs (the census's Newton and the chunk's): equal to rounding
    # (2.1e-12 apart on jax 0.12.1, whose XLA fuses the iterations otherwise; < 1e-12 on 0.10.2)
    np.testing.assert_allclose(float(pd.tH[0]), tH[stable][0], rtol=1e-11)
    assert np.all(np.asarray(pd.every_root_sought))


def test_a_lane_of_non_finite_inputs_is_reported_failed_and_spares_the_others():
    """Under `vmap`, a lane of the kernel whose inputs are NaN (a masked lane) reports its
    steps exhausted, as when it ran on to `max_steps`, its state the start (it now integrates
    over no interval: 20 s -> 0.06 s for a continuation beside such a lane, docs/benchmarks.md),
    and the finite lane's answer is the unbatched one."""
    from jaxchute import _kernel, _shooting

    options, params = jc.Options(), jc.Params()
    pi = _shooting.pack(jnp.log(1.7), 40.0, jnp.deg2rad(22.5), params)
    problem = _shooting.TopProblem(params.momentum)

    def run(q):
        return _kernel.integrate(problem, q, None, 0.0, 1.0, options, order=0)

    jets = jax.vmap(run)(jnp.stack([pi, pi.at[0].set(jnp.nan)]))
    one = run(pi)
    np.testing.assert_allclose(np.asarray(jets.y[0]), np.asarray(one.y), rtol=1e-13)
    assert bool(jets.reached[0]) == bool(one.reached)
    assert not bool(jets.reached[1])
    np.testing.assert_array_equal(np.asarray(jets.y[1]), np.asarray(problem(pi)[0]))
    assert int(jets.result._value[1]) == int(dfx.RESULTS.max_steps_reached._value)


def test_a_segment_over_traced_ends_takes_the_unit_intervals_steps():
    """A multiple-shooting segment's interval (traced ends: shifted onto the constant end
    1, `_kernel._solve`) integrates as single shooting's constant [0, 1] does when it is
    that interval, and a lane of non-finite inputs there reports its steps exhausted with
    its start as its state, beside a finite lane that keeps the unbatched answer."""
    from jaxchute import _kernel, _shooting

    options, params = jc.Options(), jc.Params()
    pi = _shooting.pack(jnp.log(1.7), 40.0, jnp.deg2rad(22.5), params)
    problem = _shooting.TopProblem(params.momentum)
    unit = _kernel.integrate(problem, pi, None, 0.0, 1.0, options, order=0)

    def segment(q, z0, z1):
        return _kernel.integrate(problem, q, None, z0, z1, options, order=0)

    zeros, ones = jnp.zeros(2), jnp.ones(2)
    jets = jax.vmap(segment)(jnp.stack([pi, pi.at[0].set(jnp.nan)]), zeros, ones)
    # the same steps over sigma in [0, 1]: equal to rounding (the times are the same)
    np.testing.assert_allclose(np.asarray(jets.y[0]), np.asarray(unit.y), rtol=1e-13)
    assert bool(jets.reached[0]) == bool(unit.reached)
    assert not bool(jets.reached[1])
    np.testing.assert_array_equal(np.asarray(jets.y[1]), np.asarray(problem(pi)[0]))
    assert int(jets.result._value[1]) == int(dfx.RESULTS.max_steps_reached._value)


def test_roots_are_finite_up_to_n_roots_and_nan_beyond(matrix_states):
    """Every case of the matrix has a finite, status-consistent answer: roots up to
    n_roots, NaN padding beyond (NaN never escapes into a reported root)."""
    n = len(MATRIX)
    res = jc.result_messages(matrix_states.result)
    assert all(r != jc.RESULTS[jc.RESULTS.invalid_input] for r in res)
    k = np.asarray(matrix_states.n_roots[:n])
    tH = np.asarray(matrix_states.tH[:n])
    for i in range(n):  # finite up to n_roots, NaN padding beyond
        assert np.all(np.isfinite(tH[i, : k[i]])) and np.all(np.isnan(tH[i, k[i] :]))


FUZZ = bool(os.environ.get("JAXCHUTE_FUZZ"))
SLOW_EXAMPLES = settings(  # about 1 s an example: no shrinking (it ran for over 5 minutes)
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    phases=[Phase.explicit, Phase.reuse, Phase.generate],
)
RANDOM_PARAMS = dict(
    a=st.floats(0.6, 3.0),
    b=st.floats(0.05, 0.25),
    beta=st.floats(1.0, 3.0),
    alpha0=st.floats(0.01, 0.2),
    z0=st.floats(0.1, 1.5),
    H=st.floats(5.0, 60.0),
    dtheta=st.floats(0.3, 15.0),
)


def _solve_at(a, b, beta, alpha0, z0, H, dtheta, second_look=True):
    """`solve` (the default program, shared) at theta_inf + dtheta; without the second
    look at a jammed verdict where `second_look` is False (the scan's verdict)."""
    params = jc.Params(a=a, b=b, beta=beta, alpha0=alpha0, z0=z0)
    theta = float(jc.theta_inf(params)) + dtheta
    with pytest.MonkeyPatch.context() as mp:
        if not second_look:
            mp.setattr(_states, "_second_look", lambda states, *args: (states, None))
        sol = jc.solve(H, theta, params, throw=False)
    return sol, np.deg2rad(theta), dict(a=a, b=b, beta=beta, alpha0=alpha0, z0=z0)


# New random examples every run (hypothesis's database, in .hypothesis/ and out of git,
# replays a failure); each costs a solve and two oracle shots per root. Layers up to 40 in
# CI: a jammed verdict between 40 and 80 gets a second look by multiple shooting, whose
# programs (25 and 30 s to compile) the thick-layer tests compile, likely on the other
# worker (all of 5-60 with JAXCHUTE_FUZZ=1). 3 examples in CI (15 before the second look,
# which costs a threshold at every jammed draw, 8 until the fit tests grew, 4 until the
# CLI and documentation tests; about 9 s each; 50 with JAXCHUTE_FUZZ=1). The second look
# runs with JAXCHUTE_FUZZ=1 only: at a random draw it may need theta_stop's last resorts
# (multiple shooting from a thinner layer, the walk), whose compilations (20-35 s) made the
# suite's time a draw (test_second_look.py checks the second look at chosen points).
@settings(SLOW_EXAMPLES, max_examples=50 if FUZZ else 3)
@given(**dict(RANDOM_PARAMS, H=st.floats(5.0, 60.0 if FUZZ else 40.0)))
def test_invariants_of_random_parameter_sets(a, b, beta, alpha0, z0, H, dtheta):
    sol, th, par = _solve_at(a, b, beta, alpha0, z0, H, dtheta, second_look=FUZZ)
    flagged = (jc.RESULTS.ill_conditioned, jc.RESULTS.too_many_roots)
    if beta == 1.0 and FUZZ:
        # Enskog-like: the flowing branch is born from t = 0, not at a fold, so theta_stop
        # (a fold) finds no threshold and a jammed verdict cannot be certified: not_converged
        flagged += (jc.RESULTS.not_converged,)
    assert sol.result in (jc.RESULTS.successful, jc.RESULTS.jammed) + flagged
    n_found = int(sol.states.n_roots)
    if sol.result == jc.RESULTS.too_many_roots:
        assert n_found == 8
    assert int(jnp.sum(sol.states.stable)) == int(bool(sol.flowing))  # exactly one if flowing
    phi, t, p, sigma = (np.asarray(x) for x in (sol.phi, sol.t, sol.p, sol.sigma))
    if bool(sol.flowing):
        assert np.all((phi > 0) & (phi < 1)) and np.all(t > 0)
        assert float(sol.max_eigenvalue) < 0
    else:
        assert np.all(t == 0) and np.all(phi == 1)
    assert np.all(np.diff(p) < 0)  # pressure decreases upwards
    assert np.all(sigma >= -1e-12)
    # none false: every root reported is a sign change of the oracle's F
    for tH in np.asarray(sol.states.tH[:n_found]):
        lo = oracle.shoot(tH * (1 - 1e-6), H, th, par)
        hi = oracle.shoot(tH * (1 + 1e-6), H, th, par)
        assert np.sign(lo) != np.sign(hi)


def _every_oracle_root_found(a, b, beta, alpha0, z0, H, dtheta):
    """None missed: every root of the oracle's 400-point scan is found, to 1e-8 (roots near
    1e-10, a nearly jammed bottom, come out to 4e-9). Reported roots may outnumber the
    scan's: it misses narrow pairs that the solver finds. With max_roots = 8 roots reported,
    more may exist (the status says so unless an ill-conditioned root takes precedence):
    the 8 largest are kept, and the oracle's roots below them are not checked."""
    sol, th, par = _solve_at(a, b, beta, alpha0, z0, H, dtheta)
    n_found = int(sol.states.n_roots)
    found = np.asarray(sol.states.tH[:n_found])
    for r in oracle.roots(H, th, par, n=400):
        if n_found == 8 and r < found[0] * (1 - 1e-8):
            continue
        assert np.min(np.abs(found / r - 1)) < 1e-8, (r, found)


# Points where random examples found roots missed by the scan (fixed since, by
# `_shooting._suspicion`) or cut off by max_roots (now the largest are kept)
FOUND_BY_FUZZING = [
    dict(a=2.0, b=0.25, beta=2.0, alpha0=0.046875, z0=1.25, H=25.0, dtheta=11.5),
    dict(a=1.796875, b=0.0784639619, beta=2.5, alpha0=0.05, z0=0.953125, H=40.0, dtheta=2.37),
    dict(a=2.606132, b=0.245523, beta=2.0, alpha0=0.048415, z0=1.177163, H=56.845, dtheta=11.5),
    # three roots 1.2887, 1.3573, 1.3684 in one interval: `not_converged` until the scan
    # refined its cliffs
    dict(a=1.9, b=0.137, beta=1.997, alpha0=0.0892, z0=0.716, H=60.0, dtheta=2.09),
]


@pytest.mark.parametrize("case", FOUND_BY_FUZZING, ids=range(len(FOUND_BY_FUZZING)))
def test_every_root_found_where_fuzzing_found_misses(case):
    _every_oracle_root_found(**case)


def test_a_pair_beside_a_root_is_found_at_its_hump_top():
    """Once a known limit of the scan (found by fuzzing): a pair at tH = 0.1320, 0.1325
    beside the root 0.1292, inside one interval of jaxchute's scan and of the oracle's
    400-point one, was missed with a good status. The top of the hump of F between the
    root and the pair (`_brackets.hump_iteration`) crosses zero. Ten roots exist: the eight
    largest are reported, and the status says so."""
    case = dict(a=1.587, b=0.1204, beta=2.41, alpha0=0.02, z0=0.1254, H=44.29, dtheta=13.88)
    sol, th, par = _solve_at(**case)
    assert sol.result == jc.RESULTS.too_many_roots
    found = np.asarray(sol.states.tH)
    dense = oracle.roots(case["H"], th, par, n=200, lo=0.125, hi=0.135)  # 4e-4 apart
    assert len(dense) == 3
    for r in dense:
        assert np.min(np.abs(found / r - 1)) < 1e-8, (r, found)
    assert bool(sol.flowing) and float(sol.tH) == found[-1]  # the largest root, stable


def test_a_pair_on_the_face_of_the_top_cliff_is_found():
    """Once a known limit of the scan (found by fuzzing): roots 1.2709, 1.4032, 1.5026 in
    one interval whose cliff two levels of refinement did not reach; the second look
    added the stable 1.5026 alone. The refinement of the top of the root range finds them
    and a pair beside them, 1.4274 and 1.4306, which the oracle's 800-point scan steps
    over: each is a sign change of the oracle's F within 2e-6. Ten roots exist: the
    eight largest are reported, and the status says so."""
    case = dict(a=1.0, b=0.17374, beta=2.91414, alpha0=0.12280, z0=0.74844, H=55.046)
    sol, th, par = _solve_at(**case, dtheta=5.3404)
    assert sol.result == jc.RESULTS.too_many_roots
    found = np.asarray(sol.states.tH)
    dense = oracle.roots(case["H"], th, par, n=800)
    assert len(dense) == 9
    for r in dense[3:]:  # the six largest of the oracle's roots, among the eight reported
        assert np.min(np.abs(found / r - 1)) < 1e-8, (r, found)
    pair = found[(found > 1.41) & (found < 1.5)]
    assert len(pair) == 2
    for r in pair:
        F = [oracle.residual(r * (1 + e), case["H"], th, par) for e in (-2e-6, 2e-6)]
        assert np.sign(F[0]) != np.sign(F[1]), r
    assert bool(sol.flowing) and float(sol.tH) == found[-1] and bool(sol.states.every_root_sought)


# Run with JAXCHUTE_FUZZ=1 (new random examples; not in CI: some draws still find narrow
# pairs that the scan steps over).
@pytest.mark.skipif(not FUZZ, reason="a known limit of the root scan: set JAXCHUTE_FUZZ=1")
@settings(SLOW_EXAMPLES, max_examples=20)
@given(**RANDOM_PARAMS)
def test_every_root_found_at_random_parameter_sets(a, b, beta, alpha0, z0, H, dtheta):
    _every_oracle_root_found(a, b, beta, alpha0, z0, H, dtheta)


# drawn examples where theta_stop(40) failed: the stable pair missed by the root scan at a
# grid angle (fixed by `_shooting._suspicion`), and a fold 1.35 e-folds in tH from its
# hump's top, rejected as too far (now: anywhere within the hump)
@example(a=1.796875, b=0.07846396190507314, beta=2.5, z0=0.953125)
@example(a=1.3732786466567926, b=0.19682895630244335, beta=1.633954857105805, z0=0.599038)
# About 1 in 40 random draws failed (NaN, `not_converged`) before theta_stop learnt to
# follow the fold curve from a thinner layer where single shooting's fold Newton diverges,
# e.g. a = 1.0163, b = 0.16456, beta = 2.1779, z0 = 0.65358 at H = 40 (now a test in
# test_fold_curve.py); since then 426 draws of these ranges (2026-12-15) all passed, so the
# random draws run in CI again (more with JAXCHUTE_FUZZ=1).
@settings(
    SLOW_EXAMPLES,
    max_examples=100 if FUZZ else 5,  # two theta_stop solves (about 0.5 s) per example
)
@given(
    a=st.floats(0.8, 2.0),
    b=st.floats(0.06, 0.2),
    beta=st.floats(1.2, 2.5),
    z0=st.floats(0.2, 1.0),
)
def test_theta_stop_decreases_with_H(a, b, beta, z0):
    """h_stop decreasing in theta is theta_stop decreasing in H (and above theta_inf)."""
    params = jc.Params(a=a, b=b, beta=beta, z0=z0)
    th = [float(jc.theta_stop(H, params, throw=False)) for H in (10.0, 40.0)]
    assert th[0] > th[1] > float(jc.theta_inf(params)), th


@settings(max_examples=50, deadline=None)
@given(
    a=st.floats(0.05, 50.0),
    b=st.floats(1e-3, 2.0),
    beta=st.floats(1.0, 4.0),
    alpha0=st.floats(1e-3, 0.5),
)
def test_theta_inf_matches_the_oracle_at_random_parameters(a, b, beta, alpha0):
    """The bulk bound over two decades of each parameter (a small program, shared)."""
    params = jc.Params(a=a, b=b, beta=beta, alpha0=alpha0)
    expected = np.rad2deg(oracle.theta_inf(dict(a=a, b=b, beta=beta, alpha0=alpha0, z0=0.5)))
    # the oracle's bounded Brent search stops at xatol 1e-12 in log alpha
    np.testing.assert_allclose(float(jc.theta_inf(params)), expected, rtol=1e-10)


# The verdict over the region that fits explore (log-uniform draws, single shooting):
# slow, an oracle scan and spectra per example.
@pytest.mark.slow
@region_settings(20)
@given(**FIT_REGION, H=st.floats(2.0, 40.0), dtheta=st.floats(0.02, 20.0))
# a draw of 2026-12-24: the stable root (tH 0.5074993) is the upper root of a pair 8.5e-5
# wide in tH at a hump top, which the 40-point window scan below steps over
@example(
    a=4.9661976343420715,
    b=0.999999940395357,
    beta=3.0,
    alpha0=0.12369351651513032,
    z0=0.11829994150663421,
    H=29.62688991121167,
    dtheta=1.6026544837854313,
)
def test_the_verdict_over_the_region_that_fits_explore(a, b, beta, alpha0, z0, H, dtheta):
    """solve's verdict with a good status is the oracle's: a flowing state is a root of the
    oracle's F (its own brentq within 1e-8) and stable by the oracle's spectrum; a jammed
    point has no root that the oracle's 400-point scan finds stable. Any other status must
    be one that says the answer is incomplete."""
    par = dict(a=a, b=b, beta=beta, alpha0=alpha0, z0=z0)
    params = jc.Params(**par)
    theta = float(jc.theta_inf(params)) + dtheta
    if theta >= 89.0:
        return
    th = math.radians(theta)
    sol = jc.solve(H, theta, params, throw=False)
    verdicts = (jc.RESULTS.successful, jc.RESULTS.jammed, jc.RESULTS.too_many_roots)
    if sol.result not in verdicts:  # no verdict: the status must say why
        honest = (jc.RESULTS.not_converged, jc.RESULTS.ill_conditioned)
        assert sol.result in honest, sol.result
    elif bool(sol.flowing):
        x = float(sol.tH)
        near = oracle.roots(H, th, par, n=40, lo=0.98 * x, hi=1.02 * x)
        if not (near.size and np.min(np.abs(near / x - 1)) < 1e-8):
            # a pair narrower than that scan's spacing: is x a root of the oracle's F? A
            # sign change of F within 1e-7 of x says so (and brentq then refines it); this
            # checks the answer, it does not start a search from it (the two ends alone: a
            # scan point at x itself, within the scan's error of zero, may take either sign)
            near = oracle.roots(H, th, par, n=2, lo=(1 - 1e-7) * x, hi=(1 + 1e-7) * x)
        assert near.size and np.min(np.abs(near / x - 1)) < 1e-8, (x, near)
        # the sign near a fold, where the marginal mode is the branch's own derivative, is
        # the same on 128 cells (jaxchute) and 400 nodes (the oracle)
        assert oracle.leading_eigenvalue(x, H, th, par) < 1e-6, x
    else:
        for r in oracle.roots(H, th, par, n=400):
            assert oracle.leading_eigenvalue(r, H, th, par) > -1e-6, r
