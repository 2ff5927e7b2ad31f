"""Thick layers by multiple shooting: states against collocation and single shooting, the
thick-layer fold theta_stop against an independent shooting maximum, theta_c, gradients."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref
from scipy.optimize import brentq, minimize_scalar

import jaxchute as jc

THICK = (100.0, 200.0, 400.0, 1000.0)


@pytest.fixture(scope="module")
def thick_states(paper):
    return {H: jc.solve(H, 22.0, paper, n_points=401) for H in THICK}


@pytest.mark.parametrize("H", THICK)
def test_thick_states_match_solve_bvp(H, thick_states):
    s = thick_states[H]
    assert s.result == jc.RESULTS.successful and bool(s.flowing)
    z, t, p = np.asarray(s.z), np.asarray(s.t), np.asarray(s.p)
    # collocation from a guess 10% off in t: it converges on its own
    b = ref.bvp(H, np.deg2rad(22.0), z, 1.1 * t, p, tol=1e-9)
    assert abs(b.sol(H)[1] / float(s.tH) - 1) < 1e-6
    assert np.max(np.abs(b.sol(z)[1] / t - 1)) < 1e-6
    assert np.max(np.abs(b.sol(z)[0] / p - 1)) < 1e-6


def test_kernel_hessian_matches_differences_of_its_tangents(paper):
    """The kernel's full-Hessian mode (the thick fold's second derivatives of a segment in
    its node state and theta) against central differences of its first derivatives."""
    from jaxchute import _multiple_shooting as ms
    from jaxchute._kernel import integrate

    D = jnp.eye(ms.N_SEGMENT_INPUTS)[jnp.array([0, 1, 2, 4])]
    problem = ms.SegmentProblem(paper.momentum)
    a0 = np.array([5.0, -0.3, 0.1, np.deg2rad(21.0)])

    def jet(a, order):
        pi = ms.segment_inputs(jnp.asarray(a[:3]), jnp.asarray(200.0), jnp.asarray(a[3]), paper)
        return integrate(problem, pi, D, 0.3, 0.32, jc.Options(), order=order)

    full = jet(a0, "hessian")
    i, j = np.triu_indices(4)
    h = 1e-5
    for k in range(4):
        e = h * np.eye(4)[k]
        fd = (np.asarray(jet(a0 + e, 1).first) - np.asarray(jet(a0 - e, 1).first)) / (2 * h)
        for m in range(i.size):  # d^2 y/(da_i da_j): row j of the tangents, differenced in i
            if i[m] == k:
                np.testing.assert_allclose(
                    np.asarray(full.second[m]), fd[j[m]], rtol=1e-6, atol=1e-6
                )
    np.testing.assert_allclose(np.asarray(full.first), np.asarray(jet(a0, 1).first), rtol=1e-12)


def test_thick_state_is_a_root_of_independent_single_shooting(thick_states):
    """At H = 100 scipy's DOP853 single shooting still resolves F: its root agrees."""
    tH = float(thick_states[100.0].tH)
    F = lambda x: ref.shoot(x, 100.0, np.deg2rad(22.0), rtol=1e-13)  # noqa: E731
    lo, hi = tH * (1 - 1e-6), tH * (1 + 1e-6)
    assert np.sign(F(lo)) != np.sign(F(hi))
    root = brentq(F, lo, hi, xtol=1e-15, rtol=1e-14)
    assert abs(root / tH - 1) < 1e-8


def test_thick_state_converges_with_H_and_is_stable(thick_states):
    tH = np.array([float(thick_states[H].tH) for H in THICK])
    assert np.all(np.abs(np.diff(tH)) < 1e-4)  # the top of a thick layer forgets its bottom
    assert all(float(thick_states[H].max_eigenvalue) < 0 for H in THICK)
    assert all(int(thick_states[H].states.n_roots) == 1 for H in THICK)


@pytest.mark.slow
def test_thick_gradients_match_finite_differences(paper):
    def tH(a, z0):
        return jc.solve(300.0, 22.0, jc.Params(a=a, z0=z0), velocity=False).tH

    g = jax.grad(tH, argnums=(0, 1))(jnp.asarray(1.3), jnp.asarray(0.5))
    for i, (x0, e) in enumerate(((1.3, 1e-5), (0.5, 1e-5))):
        args = [1.3, 0.5]
        args[i] = x0 + e
        up = float(tH(*args))
        args[i] = x0 - e
        fd = (up - float(tH(*args))) / (2 * e)
        assert abs(float(g[i]) - fd) < 1e-5 * abs(fd) + 1e-9


@pytest.fixture(scope="module")
def thick_thresholds(paper):
    return {H: jc.theta_stop(H, paper, full_output=True) for H in (100.0, 200.0, 1000.0)}


def test_thick_theta_stop_matches_independent_fold(thick_thresholds):
    """At the returned theta_stop(100) the maximum over tH of scipy's F crosses zero."""
    out = thick_thresholds[100.0]
    assert out.result == jc.RESULTS.successful
    th, tH = float(out.theta_stop_deg), float(out.tH)

    def max_F(theta_deg):
        res = minimize_scalar(
            lambda u: -ref.shoot(np.exp(u), 100.0, np.deg2rad(theta_deg), rtol=1e-13),
            bounds=(np.log(tH) - 0.2, np.log(tH) + 0.2),
            method="bounded",
            options={"xatol": 1e-10},
        )
        return -res.fun

    assert max_F(th + 2e-6) > 0 > max_F(th - 2e-6)


def test_thick_theta_stop_is_a_fold_of_the_stable_branch(thick_thresholds, paper):
    ths = [float(thick_thresholds[H].theta_stop_deg) for H in (100.0, 200.0, 1000.0)]
    assert ths[0] > ths[1] >= ths[2]  # theta_stop decreases with H
    th = ths[1]  # H = 200: a layer of H_switch = 80 does not flow at these angles
    assert bool(jc.solve(200.0, th + 2e-3, paper, velocity=False).flowing)
    assert not bool(jc.solve(200.0, th - 2e-3, paper, velocity=False, throw=False).flowing)


@pytest.mark.slow
def test_thick_theta_stop_gradient_matches_finite_differences(paper):
    g = jax.grad(lambda p: jc.theta_stop(300.0, p))(paper)
    for name in ("a", "b", "z0"):
        v0 = float(getattr(paper, name))
        e = 1e-6 * v0

        def at(v):
            return float(jc.theta_stop(300.0, eqx.tree_at(lambda q: getattr(q, name), paper, v)))

        fd = (at(jnp.asarray(v0 + e)) - at(jnp.asarray(v0 - e))) / (2 * e)
        assert abs(float(getattr(g, name)) - fd) < 1e-5 * abs(fd), name


def test_theta_c(thick_thresholds, paper):
    lim = jc.theta_c(paper)
    assert lim.result == jc.RESULTS.successful
    th_c = float(lim.theta_c_deg)
    assert float(lim.error_deg) < 1e-8
    assert abs(th_c - float(thick_thresholds[1000.0].theta_stop_deg)) < 1e-9
    # computed, not the bulk bound: above theta_inf by a margin
    assert th_c > float(lim.theta_inf_deg) + 0.1
    assert float(thick_thresholds[100.0].theta_stop_deg) > th_c
    # and no layer of H = 80 (single shooting) or 1000 flows below it
    assert not bool(jc.solve(1000.0, th_c - 2e-3, paper, velocity=False, throw=False).flowing)
    with pytest.raises(ValueError, match="H_switch"):
        jc.theta_c(paper, H=(50.0, 1000.0))
