"""Flowing states and the stable state's profiles, against the independent oracle
(`oracle.py`: the model written again with scipy alone)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from differences import central_difference

import jaxchute as jc
from jaxchute._shooting import bracketed_newton

FIG2 = (20.55, 20.90, 21.50, 22.50, 24.50, 26.50)


@pytest.mark.parametrize("H,theta", [(40.0, 22.5), (40.0, 26.5), (60.0, 22.0)])
def test_roots_match_dense_scipy_scan(H, theta, paper):
    states = jc.flowing_states(H, theta, paper)
    n = int(states.n_roots)
    expected = oracle.roots(H, np.deg2rad(theta))
    assert len(expected) >= 4  # the oracle's scan sees the landscape of Fig. 2
    assert n == len(expected)  # no root missed, none extra
    # the shooting tolerance is rtol 1e-10; roots measured within 3e-10 of the oracle's
    np.testing.assert_allclose(np.asarray(states.tH[:n]), expected, rtol=1e-9)
    assert np.all(np.isnan(np.asarray(states.tH[n:])))
    # each a zero of F: its Newton correction F / F' within 1e-11 (1 + |log tH|) in log tH
    # (Newton stops at steps below 1e-12 (1 + |log tH|); |F| itself scales with the slope,
    # 1.2e4 at the top root of (60, 22 deg))
    x = np.log(np.asarray(states.tH[:n]))
    correction = np.asarray(states.residual[:n]) / np.asarray(states.slope[:n])
    assert np.all(np.abs(correction) < 1e-11 * (1 + np.abs(x)))


def test_small_roots_found(paper):
    """(40, 26.5 deg) has six roots, the smallest below 1e-4 with a nearly jammed bottom."""
    states = jc.flowing_states(40.0, 26.5, paper)
    assert int(states.n_roots) == 6
    assert float(states.tH[0]) < 1e-4


def test_exactly_one_stable_state_at_fig2_angles(fig2_solutions):
    for th in FIG2:
        sol = fig2_solutions[th]
        assert bool(sol.flowing), th
        assert int(jnp.sum(sol.states.stable)) == 1, th
        assert float(sol.max_eigenvalue) < 0
        assert sol.result == jc.RESULTS.successful
        # the stable state is the upper root of the pair: the largest root here
        n = int(sol.states.n_roots)
        np.testing.assert_allclose(float(sol.tH), float(sol.states.tH[n - 1]), rtol=1e-14)


# (`momentum` is static: a phase-diagram program of its own, ~5-7 s of CI since the
# programs' compilation fell by a third; slow before 2026-12-25)
def test_printed_momentum_equation_does_not_flow_at_fig2_angle():
    """The paper prints t/(p+t) in the momentum balance (`momentum="printed"`); as printed, H = 40
    does not flow at 20.55 deg, where the paper's Fig. 2 shows a flowing state."""
    # the scan's verdicts (a second look at the jammed one would compile theta_stop for
    # the printed equation too)
    H, theta = np.full(4, 40.0), np.array([20.55, 20.55, 21.0, 22.5])
    printed = jc.phase_diagram(H, theta, jc.Params(momentum="printed"), second_look=False)
    assert not bool(printed.flowing[0])
    assert jc.result_messages(printed.result)[0] == jc.RESULTS[jc.RESULTS.jammed]
    consistent = jc.solve(40.0, 20.55, jc.Params())
    assert bool(consistent.flowing)


@pytest.mark.parametrize("theta", [20.90, 22.50, 26.50])
def test_profiles_match_the_oracle(theta, fig2_solutions, paper):
    """The stable state's profiles against the oracle's own (its root, its shooting
    trajectory, collocated by solve_bvp to 1e-10)."""
    sol = fig2_solutions[theta]
    th = np.deg2rad(theta)
    tH = oracle.roots(40.0, th)[-1]  # the upper root of the top pair
    np.testing.assert_allclose(float(sol.tH), tH, rtol=1e-10)  # measured 1e-11
    bvp = oracle.bvp(40.0, th, tH)
    z = np.asarray(sol.z)
    p_ref, t_ref, _ = bvp.sol(z)
    # dense output of the shooting solution at rtol 1e-10: measured within 1e-9 of the oracle
    np.testing.assert_allclose(np.asarray(sol.t), t_ref, rtol=1e-8)
    np.testing.assert_allclose(np.asarray(sol.p), p_ref, rtol=1e-8)
    np.testing.assert_allclose(np.asarray(sol.phi), p_ref / (p_ref + t_ref), rtol=1e-8)
    # velocity: dv/dz = k sigma/(g sqrt t), v(0) = 0, by the trapezoid rule on a dense mesh
    # of the collocated state (measured within 1.1e-9)
    zz = np.linspace(0, 40.0, 20001)
    pp, tt, _ = bvp.sol(zz)
    vmax = oracle.velocity(zz, pp, tt, th)[-1]
    np.testing.assert_allclose(float(sol.v[-1]), vmax, rtol=1e-8)
    assert float(sol.v[0]) == 0.0


def test_gradients_match_finite_differences(paper):
    """Reverse-mode derivatives of tH (implicit function theorem at the root), of profile
    values (vmax, phi(0), t(0), z) and of another root of F w.r.t. H, theta and every
    parameter, against central differences: `solve`'s tangent rule at its known states,
    at the default options (before the rule, `jax.jacrev` of a default `solve` was NaN:
    the multiple-shooting branch of the traced program leaked into it)."""
    H, theta = 40.0, 21.5
    names = ("a", "b", "beta", "alpha0", "z0")

    # tH of the stable state, v at the top, phi and t at the bottom, the smallest root (an
    # unstable state: its derivative is its own implicit-function-theorem one) and z
    def obs(H, theta, params):
        sol = jc.solve(H, theta, params)
        i = sol.z.shape[0] // 2
        return jnp.stack([sol.tH, sol.v[-1], sol.phi[0], sol.t[0], sol.states.tH[0], sol.z[i]])

    # (default n_points: the tangent program of test_second_look.py's derivatives too)
    jac = jax.jacrev(obs, argnums=(0, 1, 2))(H, theta, paper)
    named = {"H": (jac[0], H), "theta": (jac[1], theta)}
    for name in names:
        named[name] = (getattr(jac[2], name), float(getattr(paper, name)))
    for name, (g, x0) in named.items():
        # steps of 1e-5 (beta's derivatives are small, -9e-4 for tH: its differences need
        # 1e-4 to rise above rounding); measured 2e-12 to 6e-7 relative
        h = (1e-4 if name == "beta" else 1e-5) * abs(x0)

        # the differences by the default program (the one of `fig2_solutions`, compiled
        # already): for a concrete H = 40 it is single shooting too
        def f(x, name=name):
            if name == "H":
                return np.asarray(obs(x, theta, paper))
            if name == "theta":
                return np.asarray(obs(H, x, paper))
            return np.asarray(obs(H, theta, eqx.tree_at(lambda p: getattr(p, name), paper, x)))

        fd = (f(x0 + h) - f(x0 - h)) / (2 * h)
        np.testing.assert_allclose(np.asarray(g), fd, rtol=2e-6, err_msg=name)
    # k only scales velocities: tH does not depend on it, vmax is proportional to it
    assert float(jac[2].k[0]) == 0.0 and float(jac[2].k[4]) == 0.0
    np.testing.assert_allclose(float(jac[2].k[1]), float(obs(H, theta, paper)[1]), rtol=1e-12)


def test_every_roots_derivative_matches_central_differences(paper):
    """`jax.jacrev` of `flowing_states`' tH (every root: the implicit function theorem at
    each, its census not differentiated) w.r.t. theta and a, against central differences of
    the plain calls; padding rows have a zero derivative beside their NaN."""
    H, theta, n = 40.0, 22.5, 4  # four roots (test_roots_match_dense_scipy_scan)

    def tH(theta_, a):
        return jc.flowing_states(H, theta_, eqx.tree_at(lambda p: p.a, paper, a)).tH

    jac = jax.jacrev(tH, argnums=(0, 1))(theta, 1.3)
    assert np.all(np.isfinite(np.asarray(tH(theta, 1.3))[:n]))
    for g, x0, f in ((jac[0], theta, lambda x: tH(x, 1.3)), (jac[1], 1.3, lambda x: tH(theta, x))):
        # steps of 1e-5: the differences' error falls as h^2 (1e-4 and 1e-5 gave 9.5e-6 and
        # 9.5e-8 relative at worst; at 1e-6 rounding shows, 6e-10 to 4e-7 by the program)
        h = 1e-5 * x0
        fd = (np.asarray(f(x0 + h)) - np.asarray(f(x0 - h))) / (2 * h)
        np.testing.assert_allclose(np.asarray(g)[:n], fd[:n], rtol=1e-6)
        assert np.all(np.asarray(g)[n:] == 0.0)


@pytest.mark.slow  # the user's jit of a vmapped gradient: the whole `solve` traced, ~30 s
def test_derivatives_under_jit_and_vmap_equal_the_eager_ones(paper):
    """Under the user's `jit` and `vmap` the tangent rule is traced with the census (one
    program, thin and thick lanes alike): its derivatives equal the eager `jax.grad`'s
    (stored programs), a jammed lane's are those of its jammed profiles (zero velocity),
    an invalid lane's are NaN-free zeros beside its NaN value."""

    def top_velocity(a, H):
        return jc.solve(H, 22.0, eqx.tree_at(lambda p: p.a, paper, a), throw=False).v[-1]

    Hs = jnp.array([40.0, 300.0, 5.0, -1.0])
    batch = jax.jit(jax.vmap(jax.value_and_grad(top_velocity), in_axes=(None, 0)))
    values, grads = batch(1.3, Hs)
    for j in range(2):
        v, g = jax.value_and_grad(top_velocity)(1.3, Hs[j])
        np.testing.assert_allclose(float(values[j]), float(v), rtol=1e-10)
        np.testing.assert_allclose(float(grads[j]), float(g), rtol=1e-8)
    assert float(values[2]) == 0.0 and float(grads[2]) == 0.0
    assert np.isnan(float(values[3])) and float(grads[3]) == 0.0


# slow (30-35 s in CI: the caller's jit of a vmapped `solve` is a compilation of its own);
# in CI, vmapped lanes and invalid lanes are `profiles`' (below), and new values that
# compile nothing are test_compilation_cache.py's (a fresh process, a random input)
@pytest.mark.slow
def test_vmap_equals_single_calls_and_traces_once(paper):
    """Under the user's jit and vmap: good lanes equal the single calls, bad lanes (H < 0,
    theta = 95 deg, a < 0, H = NaN) get `invalid_input` and poison nothing, and new values
    do not retrace. (One program for both checks: each user-jitted batch is a compilation
    of its own, 15-20 s.)"""
    Hs = jnp.array([40.0, 5.0, 30.0, -1.0, 40.0, 40.0, jnp.nan])
    thetas = jnp.array([22.5, 21.0, 24.0, 22.0, 95.0, 22.5, 22.5])
    a = jnp.array([1.3, 1.3, 1.3, 1.3, 1.3, -1.3, 1.3])
    good = 3

    # every H here is single-shooting: H_switch = inf keeps multiple shooting out (under
    # vmap its lax.cond would run on every lane only to be discarded)
    thin = jc.Options(H_switch=float("inf"))

    @eqx.filter_jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def batch(Hs, thetas, a):
        def one(H, th, a):
            return jc.solve(H, th, eqx.tree_at(lambda p: p.a, paper, a), options=thin, throw=False)

        return jax.vmap(one)(Hs, thetas, a)

    assert float(paper.a) == 1.3
    out = batch(Hs, thetas, a)
    batch(Hs + 1.0, thetas + 0.5, a)  # new values: no retrace (the decorator would raise)
    for i in range(good):
        # default options: for a concrete H <= H_switch the same single shooting, by the
        # program of `fig2_solutions` (compiled already)
        single = jc.solve(Hs[i], thetas[i], paper)
        assert bool(out.flowing[i]) == bool(single.flowing)
        # batched and single runs agree to the solver's accuracy (not bitwise: XLA fuses
        # the batched arithmetic differently)
        np.testing.assert_allclose(np.asarray(out.t[i]), np.asarray(single.t), rtol=1e-9)
        np.testing.assert_allclose(
            np.asarray(out.states.tH[i]), np.asarray(single.states.tH), rtol=1e-11
        )
    assert int(out.states.n_roots[0]) == 4  # as the unbatched solve finds (Fig. 2's landscape)
    bad = jc.result_names(out.result)[good:]
    assert bad == ["invalid_input"] * 4 and not np.any(np.asarray(out.flowing[good:]))
    assert np.all(np.asarray(out.states.n_roots[good:]) == 0)
    assert np.all(np.isnan(np.asarray(out.states.tH[good:])))


def test_new_values_do_not_recompile(paper):
    from jaxchute import _states

    jc.flowing_states(33.0, 23.0, paper)
    size = _states._census_jit._cached._cache_size()
    jc.flowing_states(34.0, 23.7, jc.Params(a=1.2))
    jc.flowing_states(np.float32(35.0), 24, paper)
    assert _states._census_jit._cached._cache_size() == size


def test_profiles_of_invalid_lanes_are_nan(paper):
    """Under vmap, `profiles` at invalid inputs (H < 0, theta = 95 deg, a < 0, tH < 0) is
    NaN, and the valid lane equals the unbatched call. (Once, an invalid lane returned
    numbers integrated at its invalid inputs.)"""
    tH, H, theta = 1.7, jnp.array([40.0, -1.0, 40.0, 40.0, 40.0]), 22.5
    thetas = jnp.array([theta, theta, 95.0, theta, theta])
    a = jnp.array([1.3, 1.3, 1.3, -1.3, 1.3])
    tHs = jnp.array([tH, tH, tH, tH, -tH])

    def one(t, h, th, a):
        return jc.profiles(t, h, th, eqx.tree_at(lambda p: p.a, paper, a), n_points=11)

    out = jax.vmap(one)(tHs, H, thetas, a)
    single = jc.profiles(tH, 40.0, theta, paper, n_points=11)
    for f in ("t", "phi", "p", "sigma", "v"):
        np.testing.assert_allclose(np.asarray(getattr(out, f)[0]), getattr(single, f), rtol=1e-9)
        assert np.all(np.isnan(np.asarray(getattr(out, f)[1:]))), f


def test_profiles_derivatives_match_central_differences(paper):
    """`jax.jacrev` of `profiles` (the kernel's variational equations along the trajectory)
    w.r.t. tH, theta and a, against central differences of the plain calls: t at the
    bottom, v at the top, p half way (n_points = 11: the program above)."""

    def obs(tH, theta, a):
        prof = jc.profiles(tH, 40.0, theta, eqx.tree_at(lambda p: p.a, paper, a), n_points=11)
        return jnp.stack([prof.t[0], prof.v[-1], prof.p[5]])

    x = (1.7, 22.5, 1.3)
    jac = jax.jacrev(obs, argnums=(0, 1, 2))(*x)
    for i in range(3):
        # (v's derivative in theta: steps of 1e-5 still leave 2.6e-6 of truncation)
        fd = central_difference(obs, x, i, 1e-6)
        np.testing.assert_allclose(np.asarray(jac[i]), fd, rtol=1e-6, err_msg=str(i))


# Last in the file: its jammed verdict gets a second look, which runs theta_stop's program;
# test_fit.py, on the other worker from the start, compiles that program in its first test
# (conftest's `_ORDER`), so that here it is loaded from the shared cache, not compiled at
# the same moment.
def test_thin_layer_is_jammed(paper):
    sol = jc.solve(5.0, 21.0, paper)
    assert not bool(sol.flowing)
    assert sol.result == jc.RESULTS.jammed
    assert int(sol.states.n_roots) == 0
    assert len(oracle.roots(5.0, np.deg2rad(21.0), n=200)) == 0
    assert np.isnan(float(sol.tH))
    # jammed profiles: t = 0, phi = 1, hydrostatic pressure, v = 0
    theta = np.deg2rad(21.0)
    z = np.asarray(sol.z)
    np.testing.assert_array_equal(np.asarray(sol.t), 0.0)
    np.testing.assert_array_equal(np.asarray(sol.phi), 1.0)
    np.testing.assert_allclose(np.asarray(sol.p), 0.5 * np.cos(theta) + np.cos(theta) * (5.0 - z))
    np.testing.assert_array_equal(np.asarray(sol.v), 0.0)


def test_newton_reports_no_root_from_a_bracket_without_one(paper):
    """The root scan integrates at the looser `Options.scan_rtol`, so the sign of F that it
    hands to Newton with a bracket can be wrong where a root lies within its error of a
    scan point. Newton then collapses the bracket onto an end that is no root: that must
    say `converged` False (a not_converged status), never report the end as a root. A true
    bracket of the same root converges to the oracle's root."""
    H, th = 40.0, np.deg2rad(22.5)
    r = np.log(oracle.roots(H, th)[-1])
    f = lambda x: oracle.residual(np.exp(x), H, th)  # noqa: E731
    newton = jax.jit(
        lambda lo, hi, f_lo, f_hi: bracketed_newton(lo, hi, f_lo, f_hi, H, th, paper, jc.Options())
    )
    lo, hi = r + 0.01, r + 0.02  # no root inside; F(lo) handed over with the wrong sign
    assert np.sign(f(lo)) == np.sign(f(hi))
    wrong = newton(lo, hi, -f(lo), f(hi))
    assert not bool(wrong.converged)
    right = newton(r - 0.01, r + 0.01, f(r - 0.01), f(r + 0.01))
    assert bool(right.converged)
    np.testing.assert_allclose(float(right.x), r, rtol=0, atol=1e-10)
