r"""theta_stop of thick layers: the fold of the multiple-shooting system.

At fixed H, the stable flowing state is born with its unstable partner where the
multiple-shooting Jacobian $J = \partial r/\partial u$ becomes singular. The fold is solved
as the extended (Moore-Spence) system in $(u, v, \theta)$,

$$r(u, \theta) = 0,\qquad J(u, \theta)\,v = 0,\qquad v_0 = 1,$$

($v$ the null vector, normalised by its top-temperature component) by Newton's method. Its
Jacobian needs second derivatives of the segment maps, but only along the null vector;
each segment's come from the kernel's mixed second variational equations in its own four
variables (node state and theta), and the extended Jacobian is assembled by differentiating
the algebraic conditions through each segment's second-order expansion (`_expansion`):
exact at the current iterate, with 4 + 4 derivatives per segment instead of (6M)^2. The
start is the single-shooting fold at `Options.fold_H_switch` (found there by the bracketed
search), continued in H by geometric steps with the bulk rescaling of
`_multiple_shooting`. The derivative of theta_stop is the implicit function theorem's on the
extended system.
"""

import functools as ft

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from . import _multiple_shooting as ms
from ._kernel import integrate
from ._newton import Step, newton
from ._options import Options
from ._stability import leading_eigenvalue_is_below


def _coordinates(N, H, theta, params, every_input):
    """Each segment's point in the coordinates of its expansion: (node, theta), or with
    `every_input` (static) all its inputs (node, H, theta, parameters)."""
    M = N.shape[0]
    if not every_input:
        return jnp.concatenate([N, jnp.broadcast_to(theta, (M, 1))], axis=1)
    return jax.vmap(lambda n: ms.segment_inputs(n, H, theta, params))(N)


def _extended(w, H, params, options, quad):
    """The extended residual at w = (u, v, theta) given each segment's expansion `quad`
    (in H and the parameters too where `quad` was expanded in every input: its first
    derivatives in them are then exact at the expansion point as well)."""
    m = ms.n_unknowns(options)
    u, v, theta = w[:m], w[m : 2 * m], w[2 * m]
    M = options.n_segments
    every_input = quad["at"].shape[1] == ms.N_SEGMENT_INPUTS  # (static: a shape)

    def r_of(uu, th):
        N = ms.nodes(uu, th, params, M)
        d = _coordinates(N, H, th, params, every_input) - quad["at"]
        E = (
            quad["E"]
            + jnp.einsum("kij,kj->ki", quad["J"], d)
            + 0.5 * jnp.einsum("kijl,kj,kl->ki", quad["H"], d, d)
        )
        return ms.assemble(N, E)

    r, Jv = jax.jvp(lambda uu: r_of(uu, theta), (u,), (v,))
    return jnp.concatenate([r, Jv, v[:1] - 1.0])


def _extended_structure(options):
    """Sparsity pattern and column colouring (see `_multiple_shooting.residual_structure`)
    of the extended system's Jacobian: rows (r, J v, v_0 - 1), columns (u, v, theta); the
    theta column is dense and has a colour of its own."""
    P, c = ms.residual_structure(options.n_segments)
    m = P.shape[0]
    none, dense = np.zeros((m, m), dtype=bool), np.ones((m, 1), dtype=bool)
    last = np.zeros((1, 2 * m + 1), dtype=bool)
    last[0, m] = True  # v_0 - 1
    pattern = np.block([[P, none, dense], [P, P, dense]])
    colours = np.concatenate([c, c.max() + 1 + c, [2 * c.max() + 2]])
    return np.concatenate([pattern, last]), colours


def extended_jacobian(w, H, params, options, quad):
    """The extended system's Jacobian at w (exact at the expansion point `quad`)."""
    f = lambda ww: _extended(ww, H, params, options, quad)  # noqa: E731
    return ms.compressed_jacfwd(f, w, *_extended_structure(options))


def _expansion(w, H, params, options, every_input=False):
    r"""Each segment's end state, its first derivatives in (node, theta), and a symmetric
    stand-in for its second derivatives that is exact along the null vector; with
    `every_input` (static) in every segment input (node, H, theta, parameters), for the
    implicit function theorem (`_implicit_extended_jvp`).

    The extended system's Jacobian at w needs the segments' second derivatives only
    contracted with the null vector's direction $d_k$ in segment k's inputs,
    $g_k = D^2E_k[d_k, \cdot]$ (the rows of $J v$ differentiated in u and theta), never
    the whole Hessian. The kernel's mixed second derivatives (``order=2``) give exactly those
    for four directions whose first is $d_k$ (the coordinate directions with the one of
    $d_k$'s largest component replaced by $d_k$), at about half the cost of the ten pairs of
    the whole Hessian (18-20 against 33-39 ms per expansion of 64 uniform segments at
    H = 250, side by side). `_extended` evaluates its
    quadratic model at the expansion point with the symmetric tensor
    $S[a, b] = g(a)\,(c\cdot b) + (c\cdot a)\,g(b) - (c\cdot a)(c\cdot b)\,g(d)$, $c\cdot d = 1$,
    for which $S[d, \cdot] = g$: its residual and Jacobian there are exact. In every input
    (11 directions instead of 4), S[d, b] = g(b) holds for b along H and the parameters
    too, so that the first derivatives of the residual and of J v in them are exact there:
    the implicit function theorem's right-hand side without a second integration (the
    exact system's Jacobian in H and the parameters, by forward mode through the kernel's
    variational equations, traced the segments again at one order more)."""
    m = ms.n_unknowns(options)
    u, v, theta = w[:m], w[m : 2 * m], w[2 * m]
    M = options.n_segments
    N, dN = jax.jvp(lambda uu: ms.nodes(uu, theta, params, M), (u,), (v,))
    at = _coordinates(N, H, theta, params, every_input)
    n = at.shape[1]
    # the null vector's direction (the node's components come first in both coordinates)
    d = jnp.concatenate([dN, jnp.zeros((M, n - 3))], axis=1)
    z = jnp.asarray(ms.node_zetas(M))

    # d(segment inputs)/d(the expansion's coordinates)
    I = jnp.eye(ms.N_SEGMENT_INPUTS)  # noqa: E741
    D = I if every_input else I[jnp.array([0, 1, 2, 4])]
    problem = ms.SegmentProblem(params.momentum)

    def seg(z0, z1, a, dk):
        i = jnp.argmax(jnp.abs(dk))
        none = dk[i] == 0.0  # v does not move this segment's inputs: S = 0
        dk = jnp.where(none, jnp.eye(n)[0], dk)
        # basis B = P A: A the identity with row i replaced by d, P moving row i first
        k = jnp.arange(n)
        P = jnp.eye(n)[jnp.where(k == 0, i, jnp.where(k <= i, k - 1, k))]
        e_i = jnp.eye(n)[i]
        B = P @ (jnp.eye(n) + jnp.outer(e_i, dk - e_i))
        B_inv = (jnp.eye(n) - jnp.outer(e_i, dk - e_i) / dk[i]) @ P.T  # Sherman-Morrison
        pi = a if every_input else ms.segment_inputs(a[:3], H, a[3], params)
        jet = integrate(problem, pi, B @ D, z0, z1, options, order=2)
        J = jet.first.T @ B_inv.T  # (3, n): d(end)/d(coordinate l)
        g = jet.second.T @ B_inv.T  # (3, n): D^2 E[d, coordinate l]
        c = e_i / dk[i]
        g_d = g @ dk
        S = (
            g[:, :, None] * c[None, None, :]
            + c[None, :, None] * g[:, None, :]
            - (c[:, None] * c[None, :])[None] * g_d[:, None, None]
        )
        return jet.y, J, jnp.where(none, 0.0, S), jet.reached

    E, J, S, ok = jax.vmap(seg)(z[:-1], z[1:], at, d)
    return {"at": at, "E": E, "J": J, "H": S}, jnp.all(ok)


def _exact_extended(w, H, params, options):
    """The extended residual without expansion: the exact system that the expansion's
    residual and Jacobians stand for (the tests difference it; the solver never calls it)."""
    m = ms.n_unknowns(options)
    u, v, theta = w[:m], w[m : 2 * m], w[2 * m]
    r, Jv = jax.jvp(lambda uu: ms.ms_residual(uu, H, theta, params, options), (u,), (v,))
    return jnp.concatenate([r, Jv, v[:1] - 1.0])


def _newton(w0, H, params, options, tol=1e-8, leash=(jnp.inf, jnp.inf)):
    """Newton on the extended system from w0, steps scaled as multiple shooting's
    (`_multiple_shooting.node_step_scale`) and so that theta changes by at most 0.02 rad.
    Converged when the residual and the step in (x, theta) are below `tol`: the step then
    taken is a full Newton step at an exact Jacobian, whose error is of the order of the
    square of the last step. An iterate farther than `leash` = (in x, in theta) from w0
    stops the iteration, unconverged: a continuation step that wanders off is rejected
    after a few iterations instead of all `Options.ms_iters`."""
    m = ms.n_unknowns(options)
    M = options.n_segments
    x_theta = jnp.array([0, 2 * m])

    def system(w):
        quad, ok = _expansion(w, H, params, options)
        G = _extended(w, H, params, options, quad)
        JG = extended_jacobian(w, H, params, options, quad)
        return G, JG, ok, JG

    def scaled(w, d, G, state):
        scale = jnp.minimum(ms.node_step_scale(w[:m], d[:m], M), 0.02 / jnp.abs(d[2 * m]))
        size = jnp.max(jnp.abs(d[x_theta]))
        converged = (jnp.max(jnp.abs(G[:m])) < tol) & (size < tol)
        nxt = w - scale * d
        off = (jnp.abs(nxt[0] - w0[0]) > leash[0]) | (jnp.abs(nxt[2 * m] - w0[2 * m]) > leash[1])
        return Step(scale, size, converged & ~off, off)

    JG0 = jnp.zeros((w0.shape[0], w0.shape[0]))
    out = newton(system, scaled, w0, options.ms_iters, JG0, solve=ms.solve_linear)
    return out.u, out.converged, out.last


def is_birth(w, JG, options: Options):
    r"""Whether the fold at w is the birth of a pair of states around a maximum of the
    shooting residual as theta grows: the kind of fold at which the stable state is born,
    not one where F dips below zero inside a positive run (which births a pair of unstable
    states; at the parameters of fits to experimental data such dip folds lie within
    0.003 deg of the stable branch's fold, and a continuation can land on one).

    The signs are those of single shooting's F_xx < 0 and F_theta > 0, read from the
    multiple-shooting system by Lyapunov-Schmidt reduction: eliminating the nodes by the
    continuity conditions leaves the bottom condition q = 0 (the last residual, of the sign
    of F) as a function of x = log tH. Its derivatives at the fold are, up to one positive
    factor, $l^T r_{uu}[v, v]$ and $l^T r_\theta$, with v the null vector ($v_0 = 1$) and
    l the left null vector oriented so that the reduction's factor is positive: its
    bottom multiplier (last component) positive.

    That component is exponentially small in a thick layer (1e-14 of |l| at H = 400 for
    the paper's parameters, 1e-44 at H = 600 for a fitted set), so l from a dense solve
    cannot be oriented by it. `_multiple_shooting.bottom_adjoint` computes it by back
    substitution with the bottom multiplier set to 1, and l is oriented along it. (Until
    2026-12-24 l was oriented by continuity, like the previous continuation step's l: in
    a step from H = 141 to 210 at the forterre b, z0 fit l turned by 89.4 deg, the stable
    branch's fold was taken for a dip fold and rejected, and theta_stop(210) took 16
    Newton solves where it now takes 6; a step from 190 to 195 was accepted with l turned
    by 87 deg, its orientation right by chance.) Where the two disagree (|cos| < 0.5: J
    is not singular, w is no fold) it is no birth. The bottom adjoint agrees with l to
    0.99 and better at every fold of that continuation."""
    m = ms.n_unknowns(options)
    J, r_theta = JG[:m, :m], JG[:m, 2 * m]
    curvature = JG[m : 2 * m, :m] @ w[m : 2 * m]  # d(J v)/du v = r_uu[v, v]
    oriented = ms.bottom_adjoint(J, options.n_segments)
    left = oriented
    for _ in range(2):  # inverse iteration: J is singular at the fold
        left = ms.solve_linear(J.T, left)
        left = left / jnp.linalg.norm(left)
    agree = left @ oriented
    left = jnp.where(agree < 0, -left, left)
    return (
        (left @ curvature < 0)
        & (left @ r_theta > 0)
        & (jnp.abs(agree) > 0.5)
        & jnp.all(jnp.isfinite(left))
    )


def fold_start(x, theta, H, params, options: Options):
    """Extended unknowns at a single-shooting fold (x, theta) at thickness H: the nodes of
    its trajectory and the null vector of the multiple-shooting Jacobian by inverse
    iteration."""
    u = ms.nodes_from_top(x, H, theta, params, options)
    _, J, _ = ms.linearise(u, H, theta, params, options)
    v = jnp.ones(u.shape[0])
    for _ in range(2):  # inverse iteration: J is nearly singular at the fold
        v = ms.solve_linear(J, v)
        v = v / v[0]
    return jnp.concatenate([u, v, jnp.reshape(theta, (1,))])


def _rescale(w, H_old, H_new, params, options):
    m = ms.n_unknowns(options)
    theta = w[2 * m]
    u = ms.rescale(w[:m], H_old, H_new, theta, params, options)
    return jnp.concatenate([u, w[m:]])


# The largest leading eigenvalue of the stable state's birth at H = 250 (see below)
_MARGINAL = 0.02


def is_marginal(w, H, params, options: Options):
    """Whether the fold w at H is marginally stable, as the stable state's birth is: a
    saddle-node where the stable state meets an unstable one, so that its linearised
    dynamics has one zero eigenvalue and every other one negative. A birth of two unstable
    states has a positive leading eigenvalue. At the b, z0 fit of forterre_pouliquen_2003
    a continuation from H = 160 to 250 landed on such a fold, 7.2e-5 deg above the stable
    branch's and 1.7e-4 away in log tH: its leading eigenvalue 0.106. The stable branch's
    folds' zero eigenvalue is moved by the stability grid's discretisation, more in thicker
    layers: at H = 250, 500 and 1000, 4e-3, 1.4e-2 and 5e-2 at the four-parameter fit of
    forterre_pouliquen_2003 (`tests/fit_region.FITTED`), 6e-4, 6e-3 and 1.3e-2 at that of
    pouliquen_forterre_2002, below 3e-3 at the paper's and the b, z0 fit's parameters (about
    as (H / n_cells)^2). Accepted: below `_MARGINAL` (H / 250)^2, and below `_MARGINAL` in
    thinner layers; so a birth of unstable states as clear as that one is told apart up to
    H of about 500, not in the thickest layers."""
    m = ms.n_unknowns(options)
    theta = w[2 * m]
    t = ms.temperature_on_cells(w[:m], H, theta, params, options)
    bound = _MARGINAL * jnp.maximum(1.0, (H / 250.0) ** 2)
    return leading_eigenvalue_is_below(t, H, theta, params, bound)


# Bounds on one continuation step of the fold (radians; log tH): see `continue_fold`.
_THETA_NOISE = 1e-8  # a rise of theta_stop smaller than this is Newton's noise
_MAX_D_THETA = 0.003
_MAX_D_X = 0.1


class _FoldPath(eqx.Module):
    """What `continue_fold` carries besides the fold w: theta_stop and log H at the last
    accepted point, and the slope d theta_stop / d log H over the last accepted step (0
    before the first: `continuation` needs a finite state)."""

    theta: jax.Array
    log_H: jax.Array
    slope: jax.Array


def continue_fold(w_a, H_a, H, params, options: Options, first_growth=None):
    """Continue the fold from thickness H_a to H >= H_a (first step: a thickness ratio
    `first_growth`, see `_multiple_shooting.continuation`). Each step starts from the
    bulk-similarity rescaling of the nodes plus the secant of
    `_multiple_shooting.continuation` on every unknown (without one on log tH and theta,
    which move by 0.5 and 0.3 deg between H = 40 and 80 at the paper's parameters, the caps
    below halved every other step). Returns (w, converged, slope), slope d theta_stop /
    d log H over the last step taken (0 if none was)."""
    m = ms.n_unknowns(options)
    n = w_a.shape[0]
    path_a = _FoldPath(w_a[2 * m], jnp.log(H_a), jnp.zeros(()))
    flat0, unflatten = jax.flatten_util.ravel_pytree(path_a)

    def step(state, H_, _):  # state: the fold's unknowns w (a guess), then the _FoldPath
        w_guess, path = state[:n], unflatten(state[n:])
        leash = (2.0 * _MAX_D_X, 2.0 * _MAX_D_THETA)
        w_new, ok, JG = _newton(w_guess, H_, params, options, leash=leash)
        # Stay on the stable branch's fold. Its theta_stop falls as H grows; the step
        # lands near its prediction; it is a birth around a maximum of F, and a marginally
        # stable one (`is_marginal`). A Newton that lands elsewhere fails the step, which
        # is then halved. (Seen without these: a 40 -> 80 continuation in four steps that
        # converged to another fold, 0.6 deg above theta_stop(40), at the paper's
        # parameters; at fitted parameters, dip folds 0.002 deg above the stable branch's,
        # and a birth of unstable states 7.2e-5 deg above it.)
        theta_new = w_new[2 * m]
        falls = theta_new - path.theta < _THETA_NOISE
        near = (jnp.abs(theta_new - w_guess[2 * m]) < _MAX_D_THETA) & (
            jnp.abs(w_new[0] - w_guess[0]) < _MAX_D_X
        )
        birth = is_birth(w_new, JG, options)
        ok = ok & falls & near & birth & is_marginal(w_new, H_, params, options)
        log_H = jnp.log(H_)
        new_path = _FoldPath(theta_new, log_H, (theta_new - path.theta) / (log_H - path.log_H))
        return jnp.concatenate([w_new, jax.flatten_util.ravel_pytree(new_path)[0]]), ok

    def rescale(state, h0, h1):
        return jnp.concatenate([_rescale(state[:n], h0, h1, params, options), state[n:]])

    zero = jnp.zeros(())
    state, ok = ms.continuation(
        step,
        rescale,
        jnp.concatenate([w_a, flat0]),
        (H_a, zero),
        (jnp.maximum(H, H_a), zero),
        options,
        first_growth,
        n_secant=n,
    )
    path = unflatten(state[n:])
    return state[:n], ok, path.slope


@ft.partial(jax.custom_jvp, nondiff_argnums=(3,))
def implicit_extended(w_star, H, params, options):
    """Identity on a solution of the extended fold system; implicit-function-theorem
    derivative w.r.t. H and the parameters."""
    return w_star


@implicit_extended.defjvp
def _implicit_extended_jvp(options, primals, tangents):
    w_star, H, params = primals
    _, dH, dparams = tangents
    w_star = jax.lax.stop_gradient(w_star)
    # one expansion in every segment input gives both the Jacobian in w and the one in
    # (H, params), each exact at w_star (`_expansion`)
    quad, ok = _expansion(w_star, H, params, options, every_input=True)
    JG = extended_jacobian(w_star, H, params, options, quad)
    grads = jax.jacfwd(lambda H_, pa_: _extended(w_star, H_, pa_, options, quad), argnums=(0, 1))(
        H, params
    )
    ok = ok & jnp.all(jnp.isfinite(JG))
    JG = jnp.where(ok, JG, jnp.eye(JG.shape[0]))

    def coefficient(g):
        c = -jnp.linalg.solve(JG, g)
        return jnp.where(ok & jnp.all(jnp.isfinite(c)), c, 0.0)

    coef = jax.tree_util.tree_map(coefficient, grads)
    dw = jax.tree_util.tree_reduce(
        jnp.add, jax.tree_util.tree_map(lambda c, d: c * d, coef, (dH, dparams))
    )
    return w_star, dw


class _ThicknessSearch(eqx.Module):
    """Loop state of `thickness_at`: a bracket [H_lo, H_hi] of the thickness at which the
    fold curve reaches the angle, g = theta_stop - theta at each end (g_lo > 0 > g_hi once
    `bracketed`), the fold at H_lo to continue from with the slope of theta_stop there,
    and the last evaluation."""

    k: jax.Array
    w_lo: jax.Array
    s_lo: jax.Array  # log H_lo
    g_lo: jax.Array  # (g_lo, g_hi: halved by Illinois where an end is kept)
    gap_lo: jax.Array  # g at H_lo itself, for Newton
    slope_lo: jax.Array  # d theta_stop / d log H at H_lo (0: unknown, at the anchor)
    s_hi: jax.Array
    g_hi: jax.Array
    moved: jax.Array  # which end the last step replaced (1 lo, -1 hi): Illinois's memory
    bracketed: jax.Array
    w: jax.Array  # the last fold evaluated, at exp(s)
    s: jax.Array
    g: jax.Array  # g there
    slope: jax.Array  # d theta_stop / d log H there (0 if that continuation took no step)
    converged: jax.Array
    lost: jax.Array  # a continuation failed
    beyond: jax.Array  # theta_stop(H_max) > theta


def _next_thickness(c: _ThicknessSearch, options: Options):
    """log H of the next evaluation: Newton from the thin end (its slope is the last
    continuation step's), inside the bracket; regula falsi (Illinois) where Newton's step
    leaves it; from the anchor, whose slope is unknown, a first step of
    `Options.ms_first_growth`."""
    has_slope = c.slope_lo < 0
    tangent = c.s_lo + jnp.where(
        has_slope,
        jnp.minimum(-c.gap_lo / c.slope_lo, jnp.log(options.ms_growth)),
        jnp.log(options.ms_first_growth),
    )
    secant = c.s_lo - c.g_lo * (c.s_hi - c.s_lo) / (c.g_hi - c.g_lo)
    s = jnp.where(c.bracketed & ~(has_slope & (tangent < c.s_hi)), secant, tangent)
    return jnp.minimum(s, jnp.log(options.H_max))


def thickness_at(theta, w_a, H_a, params, options: Options, active=True):
    """The thickness at which the stable branch's fold curve, followed by multiple
    shooting from its fold w_a at H_a (where theta_stop(H_a) > theta), reaches the angle
    theta: `h_stop` of a thick layer, the inverse of `continue_fold`.

    Newton on g(log H) = theta_stop - theta from the thinner end of a bracket, the slope
    taken from the continuation's last step (no derivative is integrated): theta_stop
    falls ever more slowly towards theta_c as H grows, so Newton's tangent stays on the
    jammed side and every evaluation continues the fold a short way from the last one (a
    continuation runs towards thicker layers only). Where a step overshoots the crossing
    it brackets it, and regula falsi (Illinois) takes over wherever Newton's step would
    leave the bracket. At most `Options.H_max`. (Thicknesses doubled until bracketed,
    then regula falsi from the thinner end, as before 2026-12-17, continued h_stop(20.1)
    over 23 steps, 11 of them from 40 to 80; this takes 7.) Returns (w, H, converged,
    beyond, spread), `beyond` where theta_stop(H_max) > theta, `spread` the relative error
    of H that theta_stop's own error allows (near theta_c theta_stop is flat: at the
    paper's parameters 4e-11 rad per e-fold of H at H = 300, where H_stop is determined to
    1e-3 only)."""
    m = ms.n_unknowns(options)
    s_max = jnp.log(options.H_max)
    s_a = jnp.log(H_a)

    def body(c: _ThicknessSearch) -> _ThicknessSearch:
        s = _next_thickness(c, options)
        # from a fold beyond H_a the bulk rescaling predicts well: long first steps
        growth = jnp.where(c.s_lo > s_a, options.ms_growth, options.ms_first_growth)
        w, ok, slope = continue_fold(c.w_lo, jnp.exp(c.s_lo), jnp.exp(s), params, options, growth)
        g = w[2 * m] - theta
        above = g > 0  # still jammed at exp(s): the new thinner end
        # Illinois: an end kept twice in a row has its g halved, so the secant moves it
        g_lo = jnp.where(above, g, jnp.where(c.moved == -1, 0.5 * c.g_lo, c.g_lo))
        g_hi = jnp.where(above, jnp.where(c.moved == 1, 0.5 * c.g_hi, c.g_hi), g)
        bracketed = c.bracketed | ~above
        width = jnp.where(
            bracketed, jnp.where(above, c.s_hi, s) - jnp.where(above, s, c.s_lo), jnp.inf
        )
        # (a step from the thin end below the tolerance in log H: Newton's correction)
        small = jnp.abs(s - c.s_lo) < _LOG_H_TOL
        beyond = ok & ~bracketed & (s >= s_max)
        converged = ok & ~beyond & ((jnp.abs(g) < _THETA_TOL) | (width < _LOG_H_TOL) | small)
        return _ThicknessSearch(
            k=c.k + 1,
            w_lo=jnp.where(above, w, c.w_lo),
            s_lo=jnp.where(above, s, c.s_lo),
            g_lo=jnp.where(c.bracketed | above, g_lo, c.g_lo),
            gap_lo=jnp.where(above, g, c.gap_lo),
            slope_lo=jnp.where(above, slope, c.slope_lo),
            s_hi=jnp.where(above, c.s_hi, s),
            g_hi=jnp.where(c.bracketed | ~above, g_hi, c.g_hi),
            moved=jnp.where(above, 1, -1),
            bracketed=bracketed,
            w=w,
            s=s,
            g=g,
            slope=slope,
            converged=converged,
            lost=~ok,
            beyond=beyond,
        )

    def cond(c: _ThicknessSearch):
        return ~c.converged & ~c.lost & ~c.beyond & (c.k < _THICKNESS_ITERS)

    g_a = w_a[2 * m] - theta
    init = _ThicknessSearch(
        k=jnp.asarray(0),
        w_lo=w_a,
        s_lo=s_a,
        g_lo=g_a,
        gap_lo=g_a,
        slope_lo=jnp.zeros(()),
        s_hi=s_max,
        g_hi=jnp.asarray(-1.0),
        moved=jnp.asarray(0),
        bracketed=jnp.asarray(False),
        w=w_a,
        s=s_a,
        g=g_a,
        slope=jnp.zeros(()),
        converged=jnp.asarray(False),
        lost=~(g_a > 0) | ~jnp.all(jnp.isfinite(w_a)) | ~jnp.asarray(active),
        beyond=jnp.asarray(False),
    )
    c = jax.lax.while_loop(cond, body, init)
    # how far H_stop is determined: theta_stop's error (the last |g| and the folds' own
    # accuracy) over its slope, relative in H
    slope = jnp.where(c.slope < 0, c.slope, c.slope_lo)
    spread = (jnp.abs(c.g) + _FOLD_THETA_ERROR) / jnp.abs(slope)
    return c.w, jnp.exp(c.s), c.converged, c.beyond, spread


# `thickness_at`: converged when theta_stop matches the angle to 1e-13 rad (the folds' own
# error) or the bracket is 1e-11 wide in log H (near theta_c, H_stop is ill-conditioned:
# theta_stop changes by 1e-13 over it); at most 40 evaluations
_THETA_TOL = 1e-13
# the error of a fold's theta_stop (radians): measured 5e-14 at H = 300 (paper's parameters),
# the error of h_stop(theta_stop(300)) (1.3e-3 relative) times theta_stop's slope there
# (4.2e-11 per e-fold, central differences over +-5 % in H)
_FOLD_THETA_ERROR = 5e-14
_LOG_H_TOL = 1e-11
_THICKNESS_ITERS = 40
