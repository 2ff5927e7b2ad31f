r"""Multiple shooting for thick layers.

Single shooting from the top is ill-conditioned for thick layers: the bottom flux F is
exponentially sensitive to the top temperature (about one e-fold every five grain diameters
for the paper's parameters), so trajectories blow off before they reach the bottom and the
roots of F hide in exponentially narrow intervals of tH. Multiple shooting cuts the layer
into `Options.n_segments` segments in $\zeta = 1 - z/H$ (uniform, with finer ones in the top and
bottom boundary layers: `node_zetas`), integrates them in parallel (`vmap`) from unknown
node states, and solves continuity and the boundary conditions together by Newton's method.

Unknowns: $u = (x, n_1, \dots, n_{M-1})$, $x = \log t_H$ and, at each interior node,
$n_k = (p_k, \ell_k, \hat q_k)$ with $\ell_k = \log\sqrt{t_k}$ and $\hat q_k = q_k/\sqrt{t_k}$
(the top node is $(p_0, x/2, 0)$). Segment $k$ starts from $n_k$ with its temperature scaled by
$\sqrt{t_k}$, so every segment integrates O(1) numbers. Residuals: continuity of
$(p, \sqrt t, q)$ at the interior nodes (relative) and $q = 0$ at the bottom.

The Newton Jacobian is structured: each segment's 3x3 Jacobian comes from the kernel's
variational equations along its node state (three tangents, not 3M), and the block-bidiagonal
matrix is assembled by differentiating the algebraic continuity conditions through the
segments' linearisations, by forward mode compressed by a colouring of its sparsity
(`compressed_jacfwd`: 6 tangents, not 3M - 2); `lineax` solves the linear systems. Steps
are damped so that $\log t$ moves by at most 1 and every pressure stays positive.

The initial guess comes from single shooting at `Options.H_switch`, where it is accurate,
continued in H by geometric steps (ratio up to `Options.ms_state_growth`). Between steps
the node states are rescaled with the bulk similarity of thick layers: deep in the layer
the local balance fixes alpha = t/(p + t), so p - p0 and t grow in proportion to H at
fixed zeta while $\hat q$ does not change. Derivatives of the solution come from the
implicit function theorem on the multiple-shooting system (`implicit_nodes`, through
`_implicit`), never from the Newton iterations.
"""

import functools as ft

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np

from ._implicit import implicit_solution
from ._kernel import integrate
from ._model import top_pressure
from ._newton import Step, newton
from ._options import Options
from ._shooting import PARAMETER_INPUTS, params_of, trajectory, zero_if_nonfinite
from ._stability import cell_zetas

N_SEGMENT_INPUTS = 5 + len(PARAMETER_INPUTS)  # (p, log sqrt t, q/sqrt t), H, theta, params


class SegmentProblem(eqx.Module):
    """Inputs -> (start state, integration arguments) of one segment from its node state
    (p, log sqrt t, q/sqrt t); the temperature variables are scaled by the node's sqrt t."""

    momentum: str = eqx.field(static=True)
    velocity: bool = eqx.field(static=True, default=False)

    def __call__(self, pi):
        p, ell, qh, H, theta = pi[0], pi[1], pi[2], pi[3], pi[4]
        params = params_of(pi[5:], self.momentum)
        y0 = [p, jnp.ones_like(p), qh] + ([jnp.zeros_like(p)] if self.velocity else [])
        return jnp.stack(y0), (H, theta, params, jnp.exp(ell))


def segment_inputs(n, H, theta, params):
    leaves = [n[0], n[1], n[2], H, theta] + [getattr(params, k) for k in PARAMETER_INPUTS]
    return jnp.stack([jnp.asarray(v, dtype=float) for v in leaves])


def _segment_ok(result):
    # an event (t = 0 inside a segment) or exhausted steps: not a valid trial point
    return (result == dfx.RESULTS.successful).astype(float)


@ft.partial(jax.custom_jvp, nondiff_argnums=(3, 4, 5))
def _segment_map(zeta0, zeta1, pi, momentum, options, velocity=False):
    """End state of a segment (with `velocity`, static, -v accumulated over it too) and 1.0
    if it integrated to its end; derivatives w.r.t. every input from the kernel's first
    variational equation."""
    problem = SegmentProblem(momentum, velocity)
    jet = integrate(problem, pi, None, zeta0, zeta1, options, order=0, velocity=velocity)
    return jet.y, _segment_ok(jet.result)


@_segment_map.defjvp
def _segment_map_jvp(momentum, options, velocity, primals, tangents):
    zeta0, zeta1, pi = primals
    dpi = tangents[2]
    U = jnp.eye(N_SEGMENT_INPUTS)
    problem = SegmentProblem(momentum, velocity)
    jet = integrate(problem, pi, U, zeta0, zeta1, options, order=1, velocity=velocity)
    dy = zero_if_nonfinite(jet.first).T @ dpi
    return (jet.y, _segment_ok(jet.result)), (dy, jnp.zeros(()))


# segments of a uniform grid's end segments halved repeatedly (top, bottom): see node_zetas
_TOP_HALVINGS = 4
_BOTTOM_HALVINGS = 2


def node_zetas(n_segments):
    """zeta of the nodes, top (0) to bottom (1): numpy constants.

    A uniform grid of n_segments - 6 segments whose first segment is cut at 1/16, 1/8, 1/4
    and 1/2 of its width and whose last at 1/2 and 1/4 from the bottom. Why: the segments
    are integrated in parallel, so every Newton iteration waits for the segment with the
    most Runge-Kutta steps, and the steps crowd in the top and bottom boundary layers
    (steps of 0.07-0.1 grain diameters at the top against 0.9 in the bulk at rtol 1e-10).
    On a uniform grid of 64 segments the top segment took 34 of them at H = 250 and 62 at
    H = 1000, where the median segment took 5 and 17. (Grids of fewer than 16 segments are
    uniform.)"""
    if n_segments < 16:
        return np.linspace(0.0, 1.0, n_segments + 1)
    n = n_segments - _TOP_HALVINGS - _BOTTOM_HALVINGS
    z = np.linspace(0.0, 1.0, n + 1)
    top = z[1] * 0.5 ** np.arange(_TOP_HALVINGS, 0, -1)
    bottom = 1.0 - (1.0 - z[-2]) * 0.5 ** np.arange(1, _BOTTOM_HALVINGS + 1)
    return np.concatenate([z[:1], top, z[1:-1], bottom, z[-1:]])


def n_unknowns(options: Options):
    return 3 * options.n_segments - 2


def nodes(u, theta, params, n_segments):
    """(M, 3) array of segment start states (p, log sqrt t, q/sqrt t), top node first."""
    top = jnp.stack([top_pressure(theta, params), 0.5 * u[0], jnp.zeros_like(u[0])])
    return jnp.concatenate([top[None], u[1:].reshape(n_segments - 1, 3)])


def _segment_end(zeta0, zeta1, n, H, theta, params, options):
    """End state (p, w/w_node, q/w_node) of the segment started at node state n, and
    whether it integrated to its end. Differentiable in every argument."""
    pi = segment_inputs(n, H, theta, params)
    zeta0, zeta1 = jnp.asarray(zeta0, dtype=float), jnp.asarray(zeta1, dtype=float)
    end, ok = _segment_map(zeta0, zeta1, pi, params.momentum, options)
    return end, ok > 0.5


def _ends(N, H, theta, params, options):
    z = jnp.asarray(node_zetas(options.n_segments))
    return jax.vmap(lambda z0, z1, n: _segment_end(z0, z1, n, H, theta, params, options))(
        z[:-1], z[1:], N
    )


def assemble(N, E):
    """Continuity of (p, sqrt t, q) at the interior nodes, and q = 0 at the bottom."""
    ratio = jnp.exp(N[:-1, 1] - N[1:, 1])  # sqrt(t_k / t_{k+1})
    c_p = E[:-1, 0] / N[1:, 0] - 1.0
    c_w = E[:-1, 1] * ratio - 1.0
    c_q = E[:-1, 2] * ratio - N[1:, 2]
    return jnp.concatenate([jnp.stack([c_p, c_w, c_q], axis=1).ravel(), E[-1:, 2]])


def ms_residual(u, H, theta, params, options: Options):
    N = nodes(u, theta, params, options.n_segments)
    E, _ = _ends(N, H, theta, params, options)
    return assemble(N, E)


def residual_structure(n_segments):
    """Sparsity pattern of d(residual)/du, (3M-2)^2 numpy booleans, and a colouring of its
    columns in which no two columns of one colour share a row.

    Residual rows k (continuity at node k + 1) involve nodes k and k + 1, the bottom
    condition node M - 1 alone; the unknowns of node k are its three numbers (node 0: x).
    Columns of nodes of one parity never meet in a row, so node parity times component
    colours the columns: 6 colours whatever M."""
    M = n_segments
    k = np.arange(3 * (M - 1)) // 3
    row_lo = np.concatenate([k, [M - 1]])
    row_hi = np.concatenate([k + 1, [M - 1]])
    i = np.arange(3 * M - 2)
    node = np.where(i == 0, 0, (i - 1) // 3 + 1)
    component = np.where(i == 0, 0, (i - 1) % 3)
    pattern = (node[None, :] == row_lo[:, None]) | (node[None, :] == row_hi[:, None])
    return pattern, 2 * component + node % 2


def compressed_jacfwd(f, x, pattern, colours):
    """The Jacobian of f at x with the sparsity `pattern`, from one forward-mode tangent
    per colour of `colours` (no two columns of one colour may share a row) instead of one
    per column (Curtis, Powell and Reid): 6 to 13 tangents of the multiple-shooting systems
    in place of 190 to 381. JAX has no sparse Jacobian of its own."""
    seeds = (colours[None, :] == np.arange(int(colours.max()) + 1)[:, None]).astype(float)
    compressed = jax.vmap(lambda s: jax.jvp(f, (x,), (jnp.asarray(s),))[1])(seeds)
    return jnp.where(pattern, compressed.T[:, colours], 0.0)


def linearise(u, H, theta, params, options: Options):
    """Residual, its (3M-2)^2 Jacobian (structured: 3 tangents per segment) and whether every
    segment integrated to its end."""
    M = options.n_segments
    N = nodes(u, theta, params, M)
    z = jnp.asarray(node_zetas(M))

    def seg(z0, z1, n):
        U = jnp.eye(N_SEGMENT_INPUTS)[:3]  # the node state's directions
        pi = segment_inputs(n, H, theta, params)
        jet = integrate(SegmentProblem(params.momentum), pi, U, z0, z1, options, order=1)
        return jet.y, jet.first.T, jet.result == dfx.RESULTS.successful

    E, JE, ok = jax.vmap(seg)(z[:-1], z[1:], N)

    def surrogate(uu):
        NN = nodes(uu, theta, params, M)
        return assemble(NN, E + jnp.einsum("kij,kj->ki", JE, NN - N))

    r = assemble(N, E)
    J = compressed_jacfwd(surrogate, u, *residual_structure(M))
    return r, J, jnp.all(ok)


def bottom_adjoint(J, n_segments):
    """The left null vector l of the multiple-shooting Jacobian J at a fold (l^T J = 0),
    oriented so that the bottom condition's multiplier is positive, of unit norm.

    Why by back substitution: the orientation is the sign of that multiplier, l's last
    component, which in a thick layer is exponentially small against |l| (1e-14 at H = 400
    for the paper's parameters): from a dense solve its sign is rounding noise. Set it to
    1 and the columns of each node give the multipliers of the continuity block above it:
    for node j, A_{j-1}^T l_{j-1} + B_j^T l_j = 0, where A_{j-1} = d(continuity at j)/dn_j
    and B_j = d(continuity at j + 1)/dn_j (for the last node, the bottom row); every block
    is a 3x3 solve and its sign is exact. Each block is rescaled by its norm (a positive
    factor, so no sign changes) and the scales are kept as logarithms, since the
    multipliers grow by orders of magnitude towards the top. The x column (node 0) is the
    fold condition itself, not used."""
    M = n_segments
    bottom = 3 * (M - 1)

    def node(j):
        return 1 + 3 * (j - 1)  # first column of node j >= 1

    A = jax.lax.dynamic_slice(J, (3 * (M - 2), node(M - 1)), (3, 3))
    b = jax.lax.dynamic_slice(J, (bottom, node(M - 1)), (1, 3))[0]
    v = jnp.linalg.solve(A.T, -b)
    first = v / jnp.linalg.norm(v)

    def up(l_next, k):  # the block of continuity row k from that of row k + 1
        A = jax.lax.dynamic_slice(J, (3 * k, node(k + 1)), (3, 3))
        B = jax.lax.dynamic_slice(J, (3 * (k + 1), node(k + 1)), (3, 3))
        v = jnp.linalg.solve(A.T, -B.T @ l_next)
        size = jnp.linalg.norm(v)
        return v / size, (v / size, jnp.log(size))

    _, (blocks, log_sizes) = jax.lax.scan(up, first, jnp.arange(M - 3, -1, -1))
    # log of each block's scale against the bottom multiplier's (0)
    log_last = jnp.log(jnp.linalg.norm(v))
    logs = jnp.concatenate([log_last + jnp.cumsum(log_sizes)[::-1], log_last[None]])
    blocks = jnp.concatenate([blocks[::-1], first[None]])  # rows 0 .. M - 2
    top = jnp.maximum(jnp.max(logs), 0.0)
    left = jnp.concatenate([(blocks * jnp.exp(logs - top)[:, None]).ravel(), jnp.exp(-top)[None]])
    return left / jnp.linalg.norm(left)


def solve_linear(J, r):
    return lx.linear_solve(lx.MatrixLinearOperator(J), r, lx.LU(), throw=False).value


def node_step_scale(u, d, M):
    """The largest fraction (at most 1) of the Newton step d at nodes u that changes log tH
    and every node's log sqrt t by at most 1 and its pressure by at most half."""
    s = d[1:].reshape(M - 1, 3)
    p = u[1:].reshape(M - 1, 3)[:, 0]
    worst = jnp.maximum(
        jnp.maximum(jnp.abs(d[0]), jnp.max(jnp.abs(s[:, 1]))),
        jnp.max(jnp.abs(s[:, 0]) / (0.5 * p)),
    )
    return 1.0 / jnp.maximum(1.0, worst)


def ms_newton(u0, H, theta, params, options: Options, tol=1e-10):
    """Damped Newton on the multiple-shooting system (steps scaled by `node_step_scale`).
    Converged when the residual is below `tol` and the step below 1e-9 relative to each
    node's scale. A trial that cannot be integrated (a segment reached t = 0) ends the
    iteration, and so does a Newton step larger than the one before it: from a
    continuation's guess Newton contracts (4-7 iterations) unless the state does not exist
    there, and a continuation step past the fold of a jammed layer ran all `ms_iters`
    iterations before it was halved (12 such tries at H = 250, 0.02 deg below theta_stop:
    6.5 s for the point, and a vmapped batch waits for its slowest lane). The continuation
    halves a rejected step as it halves an unconverged one. Returns (u, converged)."""
    M = options.n_segments

    def system(u):
        r, J, ok = linearise(u, H, theta, params, options)
        return r, J, ok, None

    def scaled(u, d, r, state):
        s = d[1:].reshape(M - 1, 3)
        n = u[1:].reshape(M - 1, 3)
        node_scale = jnp.stack([n[:, 0], jnp.ones(M - 1), 1.0 + jnp.abs(n[:, 2])], axis=1)
        rel = jnp.concatenate([d[:1], (s / node_scale).ravel()])
        size = jnp.max(jnp.abs(rel))
        converged = (jnp.max(jnp.abs(r)) < tol) & (size < 1e-9)
        diverging = (state.k > 0) & (size > state.size) & ~converged
        return Step(node_step_scale(u, d, M), size, converged, diverging)

    out = newton(system, scaled, u0, options.ms_iters, None, solve=solve_linear)
    return out.u, out.converged


def nodes_from_top(x, H, theta, params, options: Options):
    """The multiple-shooting unknowns of the single-shooting trajectory with log tH = x."""
    M = options.n_segments
    y = trajectory(x, H, theta, params, options, node_zetas(M)[1:-1])
    p, wh, qh = y[:, 0], y[:, 1], y[:, 2]
    n = jnp.stack([p, 0.5 * x + jnp.log(wh), qh / wh], axis=1)
    return jnp.concatenate([jnp.reshape(x, (1,)), n.ravel()])


def rescale(u, H_old, H_new, theta, params, options: Options):
    """Node states of a layer of H_old mapped to H_new by the bulk similarity."""
    n = u[1:].reshape(options.n_segments - 1, 3)
    p0 = top_pressure(theta, params)
    p = p0 + (n[:, 0] - p0) * (H_new / H_old)
    ell = n[:, 1] + 0.5 * jnp.log(p / n[:, 0])
    return jnp.concatenate([u[:1], jnp.stack([p, ell, n[:, 2]], axis=1).ravel()])


class _PathState(eqx.Module):
    """Where a continuation stands: the last converged solution `w` at path parameter
    `lam`, the next step length, the tries made (converged or not), and the secant: the
    part of d w/d lam that the rescaling missed on the last converged step."""

    n_tries: jax.Array
    w: jax.Array
    lam: jax.Array
    step: jax.Array
    secant: jax.Array


def continuation(
    step,
    rescale_fn,
    w0,
    start,
    end,
    options: Options,
    first_growth=None,
    n_secant=None,
    max_growth=None,
):
    """Continue a solution w0 at (H, theta) = `start` to `end` along the path
    H = H_a (H_b/H_a)**lam, theta = theta_a + (theta_b - theta_a) lam, lam from 0 to 1, with
    adaptive steps: the first is a thickness ratio `first_growth` (default
    `Options.ms_first_growth`; a quarter of the path when H does not change); each converged
    step grows by 1.5 (at most a ratio `max_growth`, default `Options.ms_growth`), each
    failed one is halved and retried from the last converged state. `step(w_guess, H,
    theta)` returns (w, converged); `rescale_fn(w, H_old, H_new)` maps a solution to a
    guess.

    The guess is the rescaling plus a secant on the first `n_secant` entries of w (default
    all): the rescaling's miss on the last converged step, per unit lam, times this step's
    length. The bulk similarity of `rescale` is exact only deep in a thick layer; the top
    boundary layer, of fixed thickness in z, shrinks in zeta as H grows, and its nodes' miss
    changes smoothly along the path. (Measured on the fold curve of the paper's parameters,
    40 -> 1000: 83 Newton iterations instead of 150, 2.8 s instead of 5.6.) Returns
    (w, converged)."""
    first_growth = options.ms_first_growth if first_growth is None else first_growth
    max_growth = options.ms_growth if max_growth is None else max_growth
    n_secant = w0.shape[0] if n_secant is None else n_secant
    (H_a, th_a), (H_b, th_b) = start, end
    log_ratio = jnp.log(H_b / H_a)
    moves_H = jnp.abs(log_ratio) > 1e-12
    safe = jnp.where(moves_H, jnp.abs(log_ratio), 1.0)
    d_first = jnp.where(moves_H, jnp.minimum(jnp.log(first_growth) / safe, 1.0), 0.25)
    d_max = jnp.where(moves_H, jnp.minimum(jnp.log(max_growth) / safe, 1.0), 1.0)

    def point(lam):
        return H_a * jnp.exp(log_ratio * lam), th_a + (th_b - th_a) * lam

    def body(s: _PathState):
        lam_next = jnp.minimum(s.lam + s.step, 1.0)
        H_cur, _ = point(s.lam)
        H_next, th_next = point(lam_next)
        base = rescale_fn(s.w, H_cur, H_next)
        dlam = lam_next - s.lam
        w_new, ok = step(base.at[:n_secant].add(s.secant * dlam), H_next, th_next)
        return _PathState(
            n_tries=s.n_tries + 1,
            w=jnp.where(ok, w_new, s.w),
            lam=jnp.where(ok, lam_next, s.lam),
            step=jnp.where(ok, jnp.minimum(s.step * 1.5, d_max), 0.5 * s.step),
            secant=jnp.where(ok, (w_new - base)[:n_secant] / dlam, s.secant),
        )

    def cond(s: _PathState):
        return (s.lam < 1.0) & (s.step > 1e-3) & (s.n_tries < options.ms_max_steps)

    finite = jnp.all(jnp.isfinite(w0))
    no_move = ~moves_H & (th_a == th_b)
    init = _PathState(
        n_tries=jnp.asarray(0),
        w=w0,
        lam=jnp.where(no_move, 1.0, 0.0),
        step=jnp.where(finite, d_first, 0.0),
        secant=jnp.zeros(n_secant, dtype=w0.dtype),
    )
    end_state = jax.lax.while_loop(cond, body, init)
    return end_state.w, (end_state.lam >= 1.0) & finite


def continue_states(u_a, start, end, params, options: Options):
    """Continue a multiple-shooting solution from (H_a, theta_a) to (H, theta) (see
    `continuation`), in steps of thickness ratio `Options.ms_state_first_growth` up to
    `Options.ms_state_growth`. Returns (u, converged).

    Why longer steps than the fold continuations take: a stable state is a regular root of
    the multiple-shooting system, and the bulk rescaling predicts it well. From H_switch =
    80 at the paper's parameters (theta_stop + 0.02 to + 6 deg) ratios (2, 4) reached H =
    400 in 2 Newton solves of 10-12 iterations instead of 6 solves of 24-28 with (1.1, 2),
    and H = 1000 in 3 (16-17 iterations) instead of 7-9 (31-35), with the same tH to 1e-10;
    (1.3, 3) and (3, 3) failed steps at H = 1000. The fold continuations keep
    (`ms_first_growth`, `ms_growth`) = (1.1, 2): with (2, 4) h_stop(20.1) took 24 solves
    instead of 7 (`benchmarks/thick_fold_work.py`)."""
    return continuation(
        lambda u, H_, th_: ms_newton(u, H_, th_, params, options),
        lambda u, h0, h1: rescale(u, h0, h1, end[1], params, options),
        u_a,
        start,
        end,
        options,
        first_growth=options.ms_state_first_growth,
        max_growth=options.ms_state_growth,
    )


class MultipleShootingResidual(eqx.Module):
    """The multiple-shooting system as a function of its unknowns (for the implicit
    function theorem)."""

    options: Options = eqx.field(static=True)

    def __call__(self, u, args):
        H, theta, params = args
        return ms_residual(u, H, theta, params, self.options)


def implicit_nodes(u_star, H, theta, params, options, ok=True):
    """Identity on a solution u* of the multiple-shooting system; its derivatives w.r.t. H,
    theta and the parameters are the implicit function theorem's."""
    return implicit_solution(u_star, ok, MultipleShootingResidual(options), (H, theta, params))


def sample(u, zeta_points, H, theta, params, options: Options, *, velocity=False, forward=False):
    """(p, t[, v]) of the multiple-shooting solution at the concrete `zeta_points`
    (ascending in zeta, i.e. from the top down); v is -v + v(H), accumulated over the
    segments. Differentiable in reverse mode through diffrax (its checkpointed adjoint),
    or with `forward` (static) in any mode by the kernel's variational equations
    (`_segment_map`).

    A point on a node takes that node's state; any other point is integrated from the node
    above it (one short integration per point, vmapped, with diffrax saving only the end:
    no save times to check, so no host callback is compiled).
    """
    M = options.n_segments
    N = nodes(u, theta, params, M)
    z = np.asarray(zeta_points, dtype=float)
    zn = node_zetas(M)
    # the node at or above each point, and whether the point is on a node
    k_node = np.clip(np.abs(z[:, None] - zn[None, :]).argmin(axis=1), 0, M - 1)
    on_node = np.isclose(z, zn[k_node], rtol=0.0, atol=1e-12)
    k = np.clip(np.searchsorted(zn, z + 1e-12, side="right") - 1, 0, M - 1)
    problem = SegmentProblem(params.momentum, velocity)
    adjoint = dfx.RecursiveCheckpointAdjoint()

    def run(z0, z1, n):
        if forward:
            pi = segment_inputs(n, H, theta, params)
            z0, z1 = jnp.asarray(z0, dtype=float), jnp.asarray(z1, dtype=float)
            return _segment_map(z0, z1, pi, params.momentum, options, velocity)[0]
        jet = integrate(
            problem,
            segment_inputs(n, H, theta, params),
            None,
            z0,
            z1,
            options,
            order=0,
            velocity=velocity,
            adjoint=adjoint,
        )
        return jet.y

    # inside a segment: from node k down to the point (on a node: length zero, not used)
    z_start = zn[k]
    z_end = np.where(on_node, zn[k + 1], z)
    y = jax.vmap(run)(jnp.asarray(z_start), jnp.asarray(z_end), N[k])
    w = y[:, 1] * jnp.exp(N[k, 1])
    # on a node: its own state (the bottom, zeta = 1, is the end of the last segment)
    at_bottom = np.isclose(z, 1.0)
    p = jnp.where(on_node & ~at_bottom, N[k_node, 0], y[:, 0])
    w = jnp.where(on_node & ~at_bottom, jnp.exp(N[k_node, 1]), w)
    if not velocity:
        return p, w * w, None
    ends = jax.vmap(run)(jnp.asarray(node_zetas(M)[:-1]), jnp.asarray(node_zetas(M)[1:]), N)
    offset = jnp.concatenate([jnp.zeros(1), jnp.cumsum(ends[:-1, 3])])
    v_local = jnp.where(on_node & ~at_bottom, 0.0, y[:, 3])
    v = jnp.where(on_node & ~at_bottom, offset[k_node], offset[k] + v_local)
    return p, w * w, v


def temperature_on_cells(u, H, theta, params, options: Options):
    """t at the stability grid's cell centres (`_stability.cell_zetas`) from the nodes u."""
    _, t, _ = sample(u, cell_zetas(options.n_cells), H, theta, params, options)
    return t[::-1]
