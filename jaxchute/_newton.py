"""The damped Newton driver shared by the package's Newton iterations on systems (the fold
system, its tracking across fit steps, multiple shooting and its extended fold system).

A caller supplies the linearisation of its system at an iterate and a step rule; the driver
owns the loop (`lax.while_loop`: a lane of a vmapped batch stops when it converges or fails
instead of running on to NaN), the linear solve, and the named loop state.
(Hand-written rather than `optimistix.Newton`: the step rules -- caps that keep an iterate on
the stable branch's fold, scaling that keeps node pressures positive, the fail-fast rules of
continuation -- have no counterpart there.) The one-dimensional root refinement of
`_shooting.bracketed_newton` is another algorithm (Newton safeguarded by bisection inside a
sign-change bracket) and keeps its own loop.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int, PyTree


class NewtonState(eqx.Module):
    k: Int[Array, ""]  # iterations done
    u: Float[Array, " n"]  # the current iterate
    converged: Bool[Array, ""]
    stopped: Bool[Array, ""]  # converged, or an iteration that cannot go on
    size: Float[Array, ""]  # the last step's size, as the step rule measures it
    last: PyTree  # the caller's data at the last evaluated iterate (its Jacobian, say)


class Step(eqx.Module):
    """What a step rule decides about a Newton step d at u: the iterate becomes
    u - scale * d unless `reject`, which keeps u and stops."""

    scale: Float[Array, ""]
    size: Float[Array, ""]
    converged: Bool[Array, ""]
    reject: Bool[Array, ""]


def newton(
    linearise: Callable,
    step_rule: Callable,
    u0: Float[Array, " n"],
    max_iters: int,
    last0: PyTree,
    solve: Callable = jnp.linalg.solve,
) -> NewtonState:
    """Newton's method from u0. `linearise(u) -> (G, J, ok, last)`: the residual, its
    Jacobian, whether u could be evaluated (a trajectory that reached t = 0 cannot), and
    data kept from the last evaluation. `step_rule(u, d, G, state) -> Step`. Stops on
    convergence, on an iterate that cannot be evaluated, on a non-finite step, on a
    rejected step, or after `max_iters` iterations."""

    def body(s: NewtonState) -> NewtonState:
        G, J, ok, last = linearise(s.u)
        d = solve(J, G)
        finite = jnp.all(jnp.isfinite(d)) & jnp.all(jnp.isfinite(G))
        d = jnp.where(finite, d, jnp.zeros_like(d))
        rule = step_rule(s.u, d, G, s)
        converged = rule.converged & ok & finite
        u = jnp.where(rule.reject, s.u, s.u - rule.scale * d)
        stopped = converged | ~ok | ~finite | rule.reject
        return NewtonState(s.k + 1, u, converged, stopped, rule.size, last)

    def cond(s: NewtonState):
        return (s.k < max_iters) & ~s.stopped

    init = NewtonState(
        jnp.asarray(0),
        u0,
        jnp.asarray(False),
        ~jnp.all(jnp.isfinite(u0)),
        jnp.asarray(jnp.inf),
        last0,
    )
    return jax.lax.while_loop(cond, body, init)
