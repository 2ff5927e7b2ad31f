"""Jammed verdicts checked against the threshold, and stable states that the root scan
misses, found along their branch (`jaxchute._missed_states`). At the parameters of the fit
of Pouliquen & Forterre's law, where the scan's verdicts were wrong at a third of random
points with H = 20-80; every state found is checked against the independent oracle (a
sign change of its F within 1e-9 of the state, and its own stability computation)."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from scipy.optimize import brentq

import jaxchute as jc
from jaxchute import _missed_states

POULIQUEN = dict(a=3.075, b=0.3443, beta=2.565, alpha0=0.05, z0=0.116)
PARAMS = jc.Params(**POULIQUEN)


def _oracle_state_at(tH, H, theta_deg, par=POULIQUEN, rel=1e-9):
    """The oracle's root of F within `rel` of tH (its F changes sign there: the pairs at
    stake are 2e-4 wide or more, so the root is this one) and its leading eigenvalue;
    None where its F does not change sign."""
    th = math.radians(theta_deg)
    lo, hi = tH * (1 - rel), tH * (1 + rel)
    F = lambda t: oracle.residual(t, H, th, par)  # noqa: E731
    if np.sign(F(lo)) == np.sign(F(hi)):
        return None
    r = brentq(F, lo, hi, xtol=1e-15)
    return r, oracle.leading_eigenvalue(r, H, th, par)


# (H, theta): points where single shooting's scan found no stable state, though one exists
# (found by random 64-point phase diagrams; 22 of the first one's 64 verdicts were wrong).
# 34.82 is a thin layer, solved by following the branch from its fold; the others are
# continued by multiple shooting from H = 40. (33.84, 22.459) was the thin one until the
# scan refined its cliffs: `test_a_pair_in_a_cliff_is_found_by_the_scan`; (56.4, 22.055)
# and (68.8, 21.738) were here until it refined the top of its root range:
# `test_the_scan_finds_the_states_at_the_top_of_its_root_range`.
MISSED = [(34.82, 22.502), (73.37, 21.579), (67.9158, 21.8907), (74.8067, 22.6597)]


def test_phase_diagram_finds_the_states_the_scan_misses():
    H, theta = (np.array(c) for c in zip(*MISSED))
    scan_only = jc.phase_diagram(H, theta, PARAMS, second_look=False)
    assert not np.any(np.asarray(scan_only.flowing))  # the scan's wrong verdicts
    pd = jc.phase_diagram(H, theta, PARAMS)
    assert np.all(np.asarray(pd.flowing))
    assert np.all(np.asarray(pd.result._value) == jc.RESULTS.successful._value)
    np.testing.assert_array_equal(np.asarray(pd.n_roots), np.asarray(scan_only.n_roots) + 1)
    for h, th, tH in zip(H, theta, np.asarray(pd.tH)):
        # a root of the oracle's F within 1e-9 (rtol 1e-10 of the shooting; measured
        # 1.5e-11 to 1.7e-11 off the oracle's root), stable by its own spectrum
        found = _oracle_state_at(tH, h, th)
        assert found is not None and found[1] < 0, (h, th)


def test_flowing_states_and_solve_report_the_state_found():
    H, theta = MISSED[0]
    states = jc.flowing_states(H, theta, PARAMS)
    assert states.result == jc.RESULTS.successful
    n = int(states.n_roots)
    tH = np.asarray(states.tH[:n])
    assert np.all(np.diff(tH) > 0)  # the state joins the roots in order
    assert int(np.sum(np.asarray(states.stable))) == 1
    # every root reported is a sign change of the oracle's F; among them the oracle's
    # roots above 0.3 (a 600-point scan, 4 times finer than their spacing), except the
    # partner of the state found, 1 % below it and still missed by the scan
    th = math.radians(theta)
    for r in tH:
        lo, hi = (oracle.shoot(r * (1 + e), H, th, POULIQUEN) for e in (-1e-6, 1e-6))
        assert np.sign(lo) != np.sign(hi), r
    expected = oracle.roots(H, th, POULIQUEN, n=600, lo=0.3, hi=1.2)
    assert len(expected) == 4
    for r in np.delete(expected, 2):
        assert np.min(np.abs(tH / r - 1)) < 1e-9, r
    assert n == 5 and abs(tH[-1] / expected[3] - 1) < 1e-9 and bool(states.stable[n - 1])
    sol = jc.solve(H, theta, PARAMS)  # default n_points: the programs of other tests
    assert bool(sol.flowing) and sol.result == jc.RESULTS.successful
    np.testing.assert_allclose(float(sol.tH), tH[-1], rtol=1e-14)
    # profiles of the state found: t(H) is its top temperature, and the bottom is hotter
    # than nothing (a flowing layer)
    np.testing.assert_allclose(float(sol.t[-1]), tH[-1], rtol=1e-12)
    assert float(sol.t[0]) > 0 and np.all(np.asarray(sol.phi) < 1)


@pytest.mark.parametrize("point", MISSED[:2], ids=["thin", "continued from H=40"])
def test_derivatives_of_a_state_found_by_the_second_look(point):
    """Under `jax.grad` the answer is the plain call's, second look included (before the
    tangent rule, the traced program kept the scan's jammed verdict: a derivative of
    zero), and the derivatives of tH and of the top velocity w.r.t. theta and a match
    central differences of the plain calls: the thin layer's state found along its branch,
    and the one continued by multiple shooting from fold_H_switch (its derivatives by single
    shooting's implicit function theorem at its tH, H <= H_switch)."""
    H, theta = point

    def obs(theta_, a):
        sol = jc.solve(H, theta_, eqx.tree_at(lambda p: p.a, PARAMS, a))
        return jnp.stack([sol.tH, sol.v[-1]])

    a0 = float(PARAMS.a)
    jac = jax.jacrev(obs, argnums=(0, 1))(theta, a0)
    assert np.all(np.asarray(obs(theta, a0)) > 0)
    for g, f, x0 in ((jac[0], lambda x: obs(x, a0), theta), (jac[1], lambda x: obs(theta, x), a0)):
        h = 1e-5 * x0
        fd = (np.asarray(f(x0 + h)) - np.asarray(f(x0 - h))) / (2 * h)
        np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-5)


def test_a_pair_in_a_cliff_is_found_by_the_scan():
    """At (33.84, 22.459 deg) one interval of the uniform scan, tH 0.658-0.811, holds three
    roots (0.6614, 0.7545, 0.7629): F falls across it 57 times faster than across its left
    neighbour. Refined as a cliff (`_shooting._suspicion`), the scan finds all three: every
    root the oracle's 600-point scan finds above 0.3, the largest stable, the count complete
    (the second look used to add the stable state alone)."""
    H, theta = 33.84, 22.459
    states = jc.flowing_states(H, theta, PARAMS)
    assert states.result == jc.RESULTS.successful and bool(states.every_root_sought)
    n = int(states.n_roots)
    tH = np.asarray(states.tH[:n])
    expected = oracle.roots(H, math.radians(theta), POULIQUEN, n=600, lo=0.3, hi=1.2)
    assert len(expected) == 4 and n == 6
    for r in expected:
        assert np.min(np.abs(tH / r - 1)) < 1e-9, r
    assert np.asarray(states.stable).sum() == 1 and bool(states.stable[n - 1])


# (H, theta): stable states on the face of a cliff of F at the top of the root range, a
# pair 1e-4 to 1e-3 wide beside a plunge of F by 1e3, which two levels of refinement left
# unresolved (then found by the second look); the third and fourth refinement of the top
# of the range (`_shooting._top_suspicious`) find them. At (68.8, 21.738) the stable root's
# slope exceeds `Options.max_slope`: found, and reported `ill_conditioned`.
AT_THE_TOP = [(56.4, 22.055), (32.4054, 22.6307), (49.78, 22.6375), (68.8, 21.738)]


def test_the_scan_finds_the_states_at_the_top_of_its_root_range():
    H, theta = (np.array(c) for c in zip(*AT_THE_TOP))
    pd = jc.phase_diagram(H, theta, PARAMS, second_look=False)  # 4 points, as above
    assert np.all(np.asarray(pd.flowing))
    expected = [jc.RESULTS.successful] * 3 + [jc.RESULTS.ill_conditioned]
    np.testing.assert_array_equal(np.asarray(pd.result._value), [r._value for r in expected])
    for h, th, tH in zip(H, theta, np.asarray(pd.tH)):
        found = _oracle_state_at(tH, h, th)  # as above: a stable root of the oracle's F
        assert found is not None and found[1] < 0, (h, th)


def _scan_of(F):
    from jaxchute._shooting import ResidualScan  # noqa: PLC0415 - private, this test's only

    x = np.linspace(0.0, 1.0, F.shape[0])
    return ResidualScan(x=jnp.asarray(x), value=jnp.asarray(F), usable=jnp.ones(F.shape, bool))


def test_the_top_is_refined_at_a_cliff_not_beside_a_simple_root():
    """The further top levels run where F may hide a pair at the top of its root range, not
    where a scan point landed next to a simple root: there the point's small |F| is a large
    jump relative to it, but F is linear (near a threshold, refinement after refinement had
    only zoomed in on the stable root)."""
    from jaxchute._shooting import _top_suspicious  # noqa: PLC0415 - private

    x = np.linspace(0.0, 1.0, 40)
    linear = 1.0 - x / (x[30] + 1e-4)  # a simple root 1e-4 above the scan point x[30]
    assert not bool(_top_suspicious(_scan_of(linear), 6))
    cliff = linear.copy()
    cliff[31:] -= 50.0  # the same root, on a plunge of F 50 times its neighbours' fall
    assert bool(_top_suspicious(_scan_of(cliff), 6))


@pytest.mark.parametrize("side", [1, -1])
def test_a_hair_either_side_of_a_fitted_threshold(side):
    """1e-6 relative from theta_stop(30) at the fitted parameters: flowing above (the pair
    is then 1e-3 wide in log tH, far below the scan's spacing), certified jammed below."""
    H = 30.0
    ts = float(jc.theta_stop(H, PARAMS))
    theta = ts * (1 + side * 1e-6)
    states = jc.flowing_states(H, theta, PARAMS)
    if side > 0:
        assert states.result == jc.RESULTS.successful
        i = int(np.argmax(np.asarray(states.stable)))
        found = _oracle_state_at(float(states.tH[i]), H, theta)
        assert found is not None and found[1] < 0
    else:
        assert states.result == jc.RESULTS.jammed
        # the oracle: no root of F in the marginal state's neighbourhood
        th = math.radians(theta)
        tH = np.linspace(0.5, 0.7, 400)
        F = np.array([oracle.residual(t, H, th, POULIQUEN) for t in tH])
        assert np.all(F < 0)


def test_a_state_sought_in_vain_is_not_converged_never_jammed(monkeypatch):
    """Above the threshold, where neither the continuation nor the branch from the fold
    finds a stable state (both made to fail here), the status says so: not `jammed`, which
    would be a wrong answer with a good status. (A branch followed to an unstable state is
    jammed: test_statuses' point at z0 = 1e-5.)"""
    H, theta = MISSED[3]
    monkeypatch.setattr(_missed_states, "_continued", lambda *a: (np.nan, np.nan, False))
    monkeypatch.setattr(_missed_states, "_along_branch", lambda *a: (np.nan, np.nan, False))
    states = jc.flowing_states(H, theta, PARAMS, throw=False)
    assert states.result == jc.RESULTS.not_converged
    with pytest.raises(RuntimeError, match="did not converge"):
        jc.flowing_states(H, theta, PARAMS)
    # the other points lie below theta_stop(30) = 21.61 deg: jammed, certified (by the
    # threshold at H = 74.8, which is lower, as theta_stop falls with H, or by their own)
    H4, theta4 = np.array([H, 30.0, 30.0, 30.0]), np.array([theta, 21.0, 21.2, 21.5])
    pd = jc.phase_diagram(H4, theta4, PARAMS)  # 4 points: the program of test_scan
    np.testing.assert_array_equal(
        np.asarray(pd.result._value),
        [jc.RESULTS.not_converged._value] + [jc.RESULTS.jammed._value] * 3,
    )


@pytest.mark.parametrize(
    "status, expected",
    [(jc.RESULTS.not_converged, jc.RESULTS.not_converged), (jc.RESULTS.beyond_range, None)],
)
def test_a_failed_threshold_certifies_nothing(monkeypatch, status, expected):
    """Where theta_stop(H) itself fails, "jammed" is not certified: `not_converged`. Where
    it is known not to exist in range, the scan's verdict stands (here `jammed`, which the
    scan says at this point)."""
    from jaxchute import _threshold

    class Failed:
        theta_stop_deg = jnp.asarray(jnp.nan)
        result = status

    monkeypatch.setattr(_threshold, "theta_stop", lambda *a, **k: Failed())
    H, theta = MISSED[3]
    states = jc.flowing_states(H, theta, PARAMS, throw=False)
    assert states.result == (jc.RESULTS.jammed if expected is None else expected)


def test_a_row_at_one_thickness_computes_its_threshold_once(monkeypatch):
    """A phase-diagram grid's row of jammed points at one H asks for theta_stop(H) once
    (it used to ask at every point above the threshold: about 1 s each). The points below
    the threshold are certified by it; those above are sought along the branch (stubbed
    here: the search itself is tested above)."""
    from jaxchute import _threshold

    calls = []
    real = _threshold.theta_stop

    def counted(H, *args, **kwargs):
        calls.append(float(H))
        return real(H, *args, **kwargs)

    monkeypatch.setattr(_threshold, "theta_stop", counted)
    monkeypatch.setattr(_missed_states, "_along_branch", lambda *a: (0.6, -1.0, True))
    H = np.full(5, 30.0)
    theta = np.array([21.0, 21.5, 22.0, 22.5, 23.0])  # theta_stop(30) = 21.61 deg
    look = _missed_states.second_look(H, theta, PARAMS, jc.Options(), np.ones(5, bool))
    assert calls == [30.0]
    np.testing.assert_array_equal(look.found, [False, False, True, True, True])
    assert not look.failed.any()
