"""Thick layers by multiple shooting: states and the thick-layer fold theta_stop against the
independent oracle (`oracle.py`: single shooting at H = 100, collocation continued in H
beyond), theta_c, gradients."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from differences import central_difference
from fit_region import FITTED
from scipy.optimize import brentq

import jaxchute as jc

THICK = (100.0, 200.0, 400.0, 1000.0)


@pytest.fixture(scope="module")
def thick_states(paper):
    return {H: jc.solve(H, 22.0, paper, n_points=401) for H in THICK}


@pytest.fixture(scope="module")
def oracle_thick():
    """The oracle's states at 22 deg: its own root at H = 100 (single shooting still
    resolves F there at rtol 1e-13), collocated, then collocation continued to each thicker
    layer from a guess built out of the thinner one."""
    th = np.deg2rad(22.0)
    tH = oracle.roots(100.0, th, n=400, rtol=1e-13)[-1]
    out = {100.0: oracle.bvp(100.0, th, tH, tol=1e-10)}
    for H0, H in zip(THICK, THICK[1:]):
        z, p, t = oracle.thick_guess(H, th, out[H0], H0)
        out[H] = oracle.collocate(H, th, z, p, t, tol=1e-10)
    out["tH(100) by shooting"] = tH
    return out


@pytest.mark.parametrize("H", THICK)
def test_thick_states_match_the_oracle(H, thick_states, oracle_thick):
    s = thick_states[H]
    assert s.result == jc.RESULTS.successful and bool(s.flowing)
    z, t, p = np.asarray(s.z), np.asarray(s.t), np.asarray(s.p)
    b = oracle_thick[H]
    # multiple shooting at rtol 1e-10 per segment: tH measured within 1e-11 of the oracle's
    # collocation, the profiles within 1e-9
    assert abs(b.sol(H)[1] / float(s.tH) - 1) < 1e-10
    assert np.max(np.abs(b.sol(z)[1] / t - 1)) < 1e-8
    assert np.max(np.abs(b.sol(z)[0] / p - 1)) < 1e-8


def test_a_narrow_stable_pair_that_coarse_scans_step_over(paper):
    """H = 120, 0.2 deg above theta_stop: the stable state is the upper root of a pair 1e-3
    apart in tH (0.82480, 0.82584). The scipy baseline's 48-point scan returns tH = 0.305
    there, and the oracle's own 600-point log scan finds six roots, all unstable. A fine
    local scan of the oracle brackets the pair, and its spectrum says that the upper root is
    the stable one. jaxchute's thick path (continued from H_switch) must land on that root."""
    H, theta_deg = 120.0, 20.20155743467439  # theta_stop(120) + 0.2 deg, paper's parameters
    # n_points = 401: the program of `thick_states` (another count would compile another)
    sol = jc.solve(H, theta_deg, paper, n_points=401, throw=False)
    th = np.deg2rad(theta_deg)
    xs = np.linspace(0.80, 0.85, 101)
    F = np.array([oracle.residual(x, H, th, rtol=1e-13) for x in xs])
    (i,) = np.where((F[:-1] > 0) & (F[1:] < 0))[0]  # the upper root of the pair: + to -
    root = brentq(lambda x: oracle.residual(x, H, th, rtol=1e-13), xs[i], xs[i + 1], xtol=1e-15)
    assert oracle.leading_eigenvalue(root, H, th, n=300) < 0
    assert bool(sol.flowing) and sol.result == jc.RESULTS.successful
    assert abs(float(sol.tH) / root - 1) < 1e-10


# slow (about 20 s, programs of its own): an internal check of the fold Newton's Jacobian; in
# CI a wrong one shows in the thick thresholds against the oracle (below, test_fold_curve.py)
@pytest.mark.slow
def test_thick_fold_jacobian_matches_differences_of_the_exact_system(paper):
    """The Jacobian Newton uses on the thick fold's extended system (assembled from each
    segment's second derivatives along the null vector only, `_thick_fold._expansion`, and
    compressed by the colouring of its sparsity) against central differences of the exact
    extended residual, which integrates every segment again at each perturbed point; and
    the same expansion in every segment input, whose derivatives in H and the parameters
    are the implicit function theorem's at a thick fold. Any w will do (the identities hold
    off the fold): the nodes of a trajectory at H = 60 and a random v."""
    from jaxchute import _multiple_shooting as ms
    from jaxchute import _thick_fold as tf

    H, th, options = 60.0, np.deg2rad(22.0), jc.Options()
    x = 0.43583610760217545  # log tH of the stable state at (60, 22 deg): t > 0 throughout
    u = ms.nodes_from_top(x, H, th, paper, options)
    m = u.shape[0]
    v = np.concatenate([[1.0], np.random.default_rng(0).normal(size=m - 1)])
    w = jnp.concatenate([u, jnp.asarray(v), jnp.array([th])])

    @jax.jit
    def jacobian(w):
        quad, ok = tf._expansion(w, H, paper, options)
        dense = jax.jacfwd(lambda ww: tf._extended(ww, H, paper, options, quad))(w)
        return tf.extended_jacobian(w, H, paper, options, quad), dense, ok

    exact = jax.jit(lambda w: tf._exact_extended(w, H, paper, options))
    J, dense, ok = jacobian(w)
    assert bool(ok)
    # the compressed Jacobian (13 tangents, by the colouring of its sparsity) is the dense
    # one (381 tangents) of the same model: no entry outside the pattern, none lost
    np.testing.assert_array_equal(np.asarray(J), np.asarray(dense))
    # x, a node's three unknowns, the last one, v's first, middle and last, theta
    for c in (0, 1, 2, 3, 95, m - 1, m, m + 4, 2 * m - 1, 2 * m):
        h = 1e-6 * max(1.0, abs(float(w[c])))
        fd = (exact(w.at[c].add(h)) - exact(w.at[c].add(-h))) / (2 * h)
        # central differences at h = 1e-6. Measured (2026-12-25) 4e-11 to 3.3e-9 of the
        # scale over these columns, 9e-10 to 8.4e-9 in H and the parameters below: the
        # adaptive solver's steps move with the inputs, the Jacobian is the discrete map's
        # along fixed steps, and they differ by about the integration tolerance (a
        # fourth-order stencil at 1e-4 or 1e-3 does no better: 2.9e-8, 5.4e-9)
        scale = float(jnp.max(jnp.abs(fd)))
        assert float(jnp.max(jnp.abs(J[:, c] - fd))) < 1e-8 * scale, c

    # the expansion in every segment input (the implicit function theorem's): the same
    # Jacobian in w, and its derivatives in H and each parameter against the exact system's
    @jax.jit
    def in_every_input(w):
        quad, ok = tf._expansion(w, H, paper, options, every_input=True)
        G = lambda H_, p_: tf._extended(w, H_, p_, options, quad)  # noqa: E731
        return tf.extended_jacobian(w, H, paper, options, quad), jax.jacfwd(G, (0, 1))(H, paper)

    J_all, (dG_dH, dG_dp) = in_every_input(w)
    np.testing.assert_allclose(np.asarray(J_all), np.asarray(J), rtol=1e-12, atol=1e-12)
    for name in ("H", "a", "b", "beta", "alpha0", "z0"):
        x0 = H if name == "H" else float(getattr(paper, name))
        h = 1e-6 * abs(x0)

        def exact_at(x, name=name):
            if name == "H":
                return tf._exact_extended(w, x, paper, options)
            return tf._exact_extended(
                w, H, eqx.tree_at(lambda q: getattr(q, name), paper, x), options
            )

        fd = (exact_at(x0 + h) - exact_at(x0 - h)) / (2 * h)
        got = dG_dH if name == "H" else getattr(dG_dp, name)
        scale = float(jnp.max(jnp.abs(fd)))
        assert float(jnp.max(jnp.abs(got - fd))) < 1e-8 * scale, name


@pytest.mark.parametrize("M", [4, 15, 16, 17, 64, 128])
def test_multiple_shooting_grid_and_jacobian_colouring(M):
    """The graded grid covers [0, 1] in M ascending segments; in the colouring of the
    Jacobian's columns no two columns of one colour share a row, and every pattern entry
    the residual's structure implies (nodes k, k + 1 for row k) is in the pattern."""
    from jaxchute import _multiple_shooting as ms

    z = ms.node_zetas(M)
    assert z.shape == (M + 1,) and z[0] == 0.0 and z[-1] == 1.0 and np.all(np.diff(z) > 0)
    pattern, colours = ms.residual_structure(M)
    assert pattern.shape == (3 * M - 2, 3 * M - 2)
    for row in pattern:
        assert len(set(colours[row])) == row.sum()
    # row 0 (continuity at node 1): x and node 1's three unknowns; the bottom row: node M-1
    assert np.flatnonzero(pattern[0]).tolist() == [0, 1, 2, 3]
    assert np.flatnonzero(pattern[-1]).tolist() == list(range(3 * M - 5, 3 * M - 2))


def test_thick_state_equals_the_oracles_single_shooting_root(thick_states, oracle_thick):
    tH = float(thick_states[100.0].tH)
    assert abs(oracle_thick["tH(100) by shooting"] / tH - 1) < 1e-10


def test_thick_state_converges_with_H_and_is_stable(thick_states):
    tH = np.array([float(thick_states[H].tH) for H in THICK])
    assert np.all(np.abs(np.diff(tH)) < 1e-4)  # the top of a thick layer forgets its bottom
    assert all(float(thick_states[H].max_eigenvalue) < 0 for H in THICK)
    assert all(int(thick_states[H].states.n_roots) == 1 for H in THICK)
    # and they say that the unstable states were not sought
    assert not any(bool(thick_states[H].states.every_root_sought) for H in THICK)


def test_thick_gradients_match_finite_differences(paper):
    """Derivatives of a thick layer's tH and profiles (multiple shooting: the implicit
    function theorem at its nodes, the profiles sampled from them in forward mode), and of
    `flowing_states`' tH (the same state, its own tangent rule) w.r.t.
    theta, a and z0, against central differences of the plain calls. (n_points = 401: the
    value's programs are those of `thick_states`; only the derivatives' compile here.)"""

    def obs(theta, a, z0):
        params = jc.Params(a=a, z0=z0)
        sol = jc.solve(300.0, theta, params, n_points=401)
        states = jc.flowing_states(300.0, theta, params)  # (its own tangent rule)
        return jnp.stack([sol.tH, sol.v[-1], sol.phi[0], sol.t[0], sol.p[200], states.tH[0]])

    x = (22.0, 1.3, 0.5)
    jac = jax.jacrev(obs, argnums=(0, 1, 2))(*x)
    for i in range(3):
        fd = central_difference(obs, x, i, 1e-5)
        # measured 1e-11 to 6e-9 relative (the differences' own error)
        np.testing.assert_allclose(np.asarray(jac[i]), fd, rtol=1e-7, err_msg=str(i))


@pytest.fixture(scope="module")
def thick_thresholds(paper):
    # (H = 250 to 1000: theta_c's chain, `test_theta_c`)
    return {H: jc.theta_stop(H, paper, full_output=True) for H in (100.0, 200.0)}


def test_thick_theta_stop_matches_the_oracle_from_scratch(thick_thresholds):
    out = thick_thresholds[100.0]
    assert out.result == jc.RESULTS.successful
    # followed by the oracle from H = 40 (its thin-layer scan) through 60 and 80
    tH_ref, th_ref = oracle.theta_stop_continued([40.0, 60.0, 80.0, 100.0])[-1]
    # the fold Newton's tolerance is 1e-10; tH as in test_threshold (quadratic F at a fold)
    np.testing.assert_allclose(float(out.theta_stop_deg), np.rad2deg(th_ref), rtol=1e-9)
    np.testing.assert_allclose(float(out.tH), tH_ref, rtol=1e-5)


def test_thick_theta_stop_is_a_fold_of_the_stable_branch(thick_thresholds, paper):
    ths = [float(thick_thresholds[H].theta_stop_deg) for H in (100.0, 200.0)]
    assert ths[0] > ths[1]  # theta_stop decreases with H
    th = ths[1]  # H = 200: a layer of H_switch = 80 does not flow at these angles
    # the configuration of `thick_states` (n_points=401): its compiled program is reused
    assert bool(jc.solve(200.0, th + 2e-3, paper, n_points=401).flowing)
    assert not bool(jc.solve(200.0, th - 2e-3, paper, n_points=401, throw=False).flowing)


@pytest.mark.parametrize("name", sorted(FITTED))
def test_a_thick_theta_stop_at_fitted_parameters_is_where_the_thick_solver_starts_to_flow(name):
    """theta_stop(400) (the fold curve followed from H = 40) against another algorithm: the
    thick layer's state continued by multiple shooting from single shooting at H = 80 and
    its own stability, with the second look (`solve`): flowing 1e-5 (relative) above,
    jammed 1e-5 below, where the oracle's single shooting cannot reach. (n_points = 401: the
    program of `thick_states`, compiled in this file's worker.)"""
    params = jc.Params(**FITTED[name])
    th = float(jc.theta_stop(400.0, params))
    above = jc.solve(400.0, th * (1 + 1e-5), params, n_points=401, throw=False)
    below = jc.solve(400.0, th * (1 - 1e-5), params, n_points=401, throw=False)
    assert above.result == jc.RESULTS.successful and bool(above.flowing)
    assert below.result == jc.RESULTS.jammed and not bool(below.flowing)


# The b, z0 fit of forterre_pouliquen_2003_glass (fits/README.md), where a chain of
# thicknesses through 160 lands on another fold at 250 (below)
FORTERRE_BZ0 = dict(a=1.3, b=0.1470103838051288, beta=1.5, alpha0=0.05, z0=0.11714257427729542)


def test_thick_theta_stop_at_the_forterre_fit_is_where_the_thick_solver_starts_to_flow():
    """theta_stop(250) (theta_c's program, the chain (250, 250, 250) from H = 40) against
    the thick solver's own state and stability (`solve`, as above): flowing 2e-5 deg above,
    jammed 2e-5 deg below. The answer the next test's chain gave lay 7.2e-5 deg above."""
    params = jc.Params(**FORTERRE_BZ0)
    th = float(jc.theta_stop(250.0, params))
    above = jc.solve(250.0, th + 2e-5, params, n_points=401, throw=False)
    below = jc.solve(250.0, th - 2e-5, params, n_points=401, throw=False)
    assert above.result == jc.RESULTS.successful and bool(above.flowing)
    assert below.result == jc.RESULTS.jammed and not bool(below.flowing)


def test_a_chain_through_160_keeps_the_stable_branchs_fold_at_250():
    """theta_c's chain (160, 250, 1000) at the forterre b, z0 fit: its link from the fold
    at 160 to 250 (one continuation step, ratio 1.56 <= ms_growth = 2) converged to a fold
    at 22.52208121 deg, tH 0.84149, where the stable branch's is at 22.52200964, tH
    0.84135 (the test above: a layer of H = 250 flows 2e-5 deg above that), and reported
    `successful` (found 2026-12-24): every other check of the continuation step passed
    there (theta falls, the fold lies near the prediction, it is a birth around a maximum
    of F). That fold's leading eigenvalue is 0.106: it births two unstable states, and
    `_thick_fold.is_marginal` now rejects the step (which is then halved)."""
    params = jc.Params(**FORTERRE_BZ0)
    lim = jc.theta_c(params, H=(160.0, 250.0, 1000.0))
    assert lim.result == jc.RESULTS.successful
    direct = float(jc.theta_stop(250.0, params))
    np.testing.assert_allclose(float(lim.theta_stop_deg[1]), direct, rtol=1e-9)


# (in CI: theta_stop(H)'s chain programs are the thick_thresholds'; its tangent program,
# the implicit function theorem at the multiple-shooting fold, is small)
def test_thick_theta_stop_gradient_matches_finite_differences(paper):
    """Every parameter's derivative of theta_stop(300) against central differences of
    steps 1e-6 relative: within 1.8e-9 measured at f976ea8 (1e-10 to 1e-9 at steps of 1e-5),
    hence 1e-7. (Its derivative in H, -6e-12 deg per grain diameter, is below what central
    differences of folds converged to 1e-12 deg resolve: test_threshold.py checks it at
    H = 60.)"""
    g = jax.grad(lambda p: jc.theta_stop(300.0, p))(paper)
    for name in ("a", "b", "beta", "alpha0", "z0"):
        v0 = float(getattr(paper, name))
        e = 1e-6 * v0

        def at(v):
            return float(jc.theta_stop(300.0, eqx.tree_at(lambda q: getattr(q, name), paper, v)))

        fd = (at(jnp.asarray(v0 + e)) - at(jnp.asarray(v0 - e))) / (2 * e)
        assert abs(float(getattr(g, name)) - fd) < 1e-7 * abs(fd), name


@pytest.mark.slow  # 40 s: theta_c's chain traced and compiled inside the caller's jit
def test_theta_c_under_jit_equals_the_concrete_call(paper):
    """Under the caller's `jit` theta_c is one program (its anchor and chain traced
    there); its checks of `H` read the array that `as_float64` made, a tracer under jit,
    with numpy, and failed before any computation. The same answer as the concrete call."""
    traced = jax.jit(lambda a: jc.theta_c(eqx.tree_at(lambda p: p.a, paper, a)).theta_c_deg)
    concrete = float(jc.theta_c(paper).theta_c_deg)
    np.testing.assert_allclose(float(traced(paper.a)), concrete, rtol=1e-13)


def test_theta_c(thick_thresholds, paper):
    lim = jc.theta_c(paper)
    assert lim.result == jc.RESULTS.successful
    th_c = float(lim.theta_c_deg)
    # (theta_c is theta_stop at the thickest H by definition: what is checked here is that
    # the sequence converges and that the states of other solvers agree with it)
    ths = np.asarray(lim.theta_stop_deg)
    assert len(ths) >= 3
    # decreasing in H, converging at least geometrically (6e-9 deg from H = 250 to 500,
    # 2e-13 from 500 to 1000), both up to 1e-11 deg (the last Newton step of a fold is
    # below 1e-11 rad; quadratic convergence leaves far less)
    assert np.all(np.diff(ths) < 1e-11)
    steps = np.abs(np.diff(ths))
    assert np.all(steps[1:] < 0.5 * steps[:-1] + 1e-11)
    np.testing.assert_allclose(float(lim.error_deg), steps[-1], rtol=1e-12)
    assert float(lim.error_deg) < 1e-8
    # computed, not the bulk bound: above theta_inf by a margin
    assert th_c > float(lim.theta_inf_deg) + 0.1
    assert float(thick_thresholds[100.0].theta_stop_deg) > th_c
    # a layer of H = 1000 (multiple shooting from a continued single-shooting state) flows
    # 2e-3 deg above theta_c and not 2e-3 deg below it
    # (n_points=401: the program of `thick_states`, already compiled)
    assert bool(jc.solve(1000.0, th_c + 2e-3, paper, n_points=401).flowing)
    assert not bool(jc.solve(1000.0, th_c - 2e-3, paper, n_points=401, throw=False).flowing)
    with pytest.raises(ValueError, match="fold_H_switch"):
        jc.theta_c(paper, H=(30.0, 1000.0))
    # the threshold curve walked from H = 2 (`test_threshold_curve.py`) goes on through
    # theta_c's program (here, where it is compiled: a second worker compiling it at the
    # same time cost the suite tens of seconds) along another chain, (117, 342, 1000)
    curve = jc.threshold_curve(paper, H=(2.0, 1000.0), n_thick=3)
    assert curve.result == jc.RESULTS.successful
    ms = np.asarray(curve.multiple_shooting)
    np.testing.assert_allclose(np.asarray(curve.H)[ms], np.geomspace(40.0, 1000.0, 4)[1:])
    assert np.all(np.diff(np.asarray(curve.theta_stop_deg)) < 1e-12)
    np.testing.assert_allclose(float(curve.theta_stop_deg[-1]), th_c, atol=1e-9)


# (in CI: theta_c's value programs are test_theta_c's, its tangent program is small)
def test_theta_c_gradient_matches_central_differences(paper):
    value, g = jax.value_and_grad(lambda p: jc.theta_c(p).theta_c_deg)(paper)
    # traced, theta_c is one program (its single-shooting start and the chain); on concrete
    # values two stored programs (the thin layers' theta_stop, then the chain): one answer
    np.testing.assert_allclose(float(value), float(jc.theta_c(paper).theta_c_deg), rtol=1e-12)
    for name in ("a", "b", "beta", "alpha0", "z0"):
        v0 = float(getattr(paper, name))
        e = 1e-5 * v0

        def at(v):
            q = eqx.tree_at(lambda p: getattr(p, name), paper, jnp.asarray(v))
            return float(jc.theta_c(q).theta_c_deg)

        fd = (at(v0 + e) - at(v0 - e)) / (2 * e)
        # central differences of step 1e-5 relative: truncation ~1e-10, rounding of the
        # folds (1e-12 deg) / 1e-5: up to ~1e-7 relative by that bound; measured at f976ea8
        # within 1.0e-9 (beta; the others 1e-11 to 1e-10), so 1e-7 catches any real error
        assert abs(float(getattr(g, name)) - fd) < 1e-7 * abs(fd), (name, g, fd)


def _singular_block_bidiagonal(M, growth, rng):
    """A matrix with the multiple-shooting Jacobian's sparsity (`residual_structure`),
    random blocks, and a node-0 column in the range of the others, so that it is singular
    with a one-dimensional left null space; `growth` scales the continuity blocks of the
    next node (A_k), so that the left null vector grows by about 1/growth per block
    towards the top (the thick layers' exponentially small bottom multiplier)."""
    from jaxchute._multiple_shooting import residual_structure

    pattern, _ = residual_structure(M)
    J = np.where(pattern, rng.normal(size=pattern.shape), 0.0)
    for k in range(M - 1):  # A_k: continuity row block k, columns of node k + 1
        c = 1 + 3 * k
        J[3 * k : 3 * k + 3, c : c + 3] = growth * (np.eye(3) + 0.3 * rng.normal(size=(3, 3)))
    J[:, 0] = J[:, 1:] @ rng.normal(size=J.shape[1] - 1)
    return J


@pytest.mark.parametrize("growth", [3.0, 1.0, 0.3])
def test_the_bottom_adjoint_is_the_left_null_vector_with_a_positive_bottom_multiplier(growth):
    """`_multiple_shooting.bottom_adjoint` on singular matrices of the multiple-shooting
    Jacobian's structure: l^T J vanishes (to 1e-15 of |J|) and the bottom multiplier is
    positive. Where numpy's SVD determines the left null vector (one singular value
    alone near zero: growth 3 and 1) it is the SVD's, to 1e-10, oriented by that
    component (0.8 and 1.6e-9 of |l| there). With growth 0.3 the bottom multiplier is
    2e-42 of |l| (62 blocks: as in thick layers) and the matrix has two singular values at
    rounding level, so the SVD's vector is not determined; the recursion's is, by the
    bottom multiplier."""
    from jaxchute._multiple_shooting import bottom_adjoint

    M = 64
    J = _singular_block_bidiagonal(M, growth, np.random.default_rng(3))
    left = np.asarray(jax.jit(bottom_adjoint, static_argnums=1)(jnp.asarray(J), M))
    assert np.linalg.norm(left @ J) < 1e-15 * np.linalg.norm(J)
    assert left[-1] > 0
    U, s, _ = np.linalg.svd(J)
    if growth >= 1:
        assert s[-1] < 1e-15 * s[0] < 1e-8 * s[-2]
        null = U[:, -1]
        np.testing.assert_allclose(left, np.sign(null[-1]) * null, atol=1e-10)
    else:
        assert left[-1] < 1e-40
