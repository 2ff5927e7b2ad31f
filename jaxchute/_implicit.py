"""The one implicit-differentiation helper, for every solution found by Newton's method.

A root of the shooting residual, a fold, a multiple-shooting state: each is differentiated by
the implicit function theorem, never through its iterations. The solution u* of
R(u, args) = 0 is passed through an identity map whose tangent is

    du* = -(dR/du)^{-1} (dR/d args) d args,

with dR/du materialised (it is small: 1x1, 2x2, or the multiple-shooting system) and the
linear system solved by LU (`jnp.linalg.solve`). The residuals' own derivatives come from
the kernel's variational equations (their `custom_jvp` rules), so no derivative traces diffrax.

Why not `optimistix.ImplicitAdjoint` / `implicit_jvp`, which does the same: it calls
`lineax.linear_solve` with `throw=True`, which compiles a host callback into every gradient
program, and JAX (0.10) does not store programs with host callbacks in its persistent
compilation cache. Here a lane whose Jacobian is singular or not
finite (a jammed or failed lane) gets a zero tangent instead, decided from primal values
only, so that the tangent stays linear in `d args` and reverse mode can transpose it.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu


def _is_none(x):
    return x is None


@eqx.filter_custom_jvp
def _identity(solution, ok, residual, args):
    return solution


@_identity.def_jvp
def _identity_jvp(primals, tangents):
    solution, ok, residual, args = primals
    t_args = tangents[3]
    if t_args is None:  # nothing upstream varies
        return solution, jnp.zeros_like(solution)
    no_tangent = jtu.tree_map(_is_none, t_args, is_leaf=_is_none)
    nondiff, diff = eqx.partition(args, no_tangent, is_leaf=_is_none)
    t_diff = eqx.filter(t_args, lambda x: x is not None, is_leaf=_is_none)

    # J and dR from one linearisation: the residual's integration (its custom_jvp rule, the
    # kernel's variational equations in every input direction) is traced once and both
    # derivatives are linear maps of it. (jacfwd for J and a jvp for dR held two copies
    # of the same integration, and XLA compiled both: one diffrax solve fewer in every
    # gradient program, `benchmarks/program_compile.py`.)
    _, linear = jax.linearize(lambda u, d: residual(u, eqx.combine(d, nondiff)), solution, diff)
    n = solution.shape[0]
    no_change = jtu.tree_map(jnp.zeros_like, diff)
    J = jax.vmap(lambda e: linear(e, no_change), out_axes=1)(jnp.eye(n, dtype=solution.dtype))
    dR = linear(jnp.zeros_like(solution), t_diff)
    good = ok & jnp.all(jnp.isfinite(J)) & (jnp.abs(jnp.linalg.det(J)) > 0)
    J = jnp.where(good, J, jnp.eye(n))
    dR = jnp.where(good, dR, 0.0)
    # `jnp.linalg.solve` rather than `lineax.linear_solve`: lineax's transpose rule (reverse
    # mode) compiles a host callback even with `throw=False`, which keeps gradient programs
    # out of the persistent cache
    du = -jnp.linalg.solve(J, dR)
    return solution, du


def implicit_solution(solution, ok, residual: eqx.Module, args):
    """`solution` (a 0-d or 1-d array with residual(solution, args) = 0 where `ok`), with
    derivatives w.r.t. `args` by the implicit function theorem (zero where not `ok`).

    `residual` is a callable `(solution, args) -> array` of the solution's shape, an
    `eqx.Module` whose fields are static.
    """
    scalar = jnp.ndim(solution) == 0
    sol = jax.lax.stop_gradient(jnp.reshape(solution, (-1,)))
    wrapped = _Flat(residual) if scalar else residual
    out = _identity(sol, jnp.asarray(ok), wrapped, args)
    return out[0] if scalar else out


class _Flat(eqx.Module):
    """A scalar residual seen as a residual of shape (1,)."""

    residual: eqx.Module

    def __call__(self, u, args):
        return jnp.reshape(self.residual(u[0], args), (1,))
