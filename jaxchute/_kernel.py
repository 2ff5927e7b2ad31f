r"""The one shooting kernel: the steady equations integrated together with their variational
equations, as one augmented ODE solved by diffrax.

Every algorithm of the package (root scans, Newton on roots and folds, multiple-shooting
segments, implicit-function-theorem derivatives) needs the end state of a trajectory and
some of its derivatives with respect to the inputs. Differentiating *through*
`diffeqsolve` (`jax.jvp`, `jax.jacfwd`, jvp-of-jvp) gives them too, but every such
transformation re-traces the whole solver loop, and those traces made programs of tens of
seconds to compile. Here the derivatives are a bigger state instead: for inputs
$\pi$ and directions $u_0, \dots, u_{k-1}$ the kernel integrates

$$y' = f(y, \pi),\qquad Y_j' = Df(y, \pi)[Y_j, u_j],\qquad
Z_j' = Df(y, \pi)[Z_j, 0] + D^2 f(y, \pi)[(Y_0, u_0), (Y_j, u_j)],$$

so that $Y_j = \partial_{u_j} y$ and $Z_j = \partial_{u_0}\partial_{u_j} y$ (``order=2``; the
first direction is the one of the mixed second derivatives: Newton on a fold needs
$F_{xx}$ and $F_{xy}$, a Moore-Spence system $D^2 r[v, \cdot]$ with the null vector's
direction first). The derivatives of the vector field are taken by `jax.jvp` of the
vector field alone, which is cheap to trace.

The step size is controlled on the primal state only, so the primal trajectory (and hence
F) is the same whatever derivatives are carried, and the tangents are exactly the
derivatives of the discrete Runge-Kutta map along those steps: Newton sees a consistent
pair (F, F').

Where the temperature reaches zero inside the interval, a boolean event stops the
integration at the end of that step (no nested root find: the depth of t = 0 is never
needed, only the fact and the positive flux there; see `_shooting`).

Single shooting's solves (the interval [0, 1], given as the Python constants 0 and 1)
run over that constant interval, not over traced ends. diffrax (0.7.1 and later) starts
each solve by stepping its end back 100 ULPs, one `nextafter` at a time: with a traced
end, 100 operations in every inlined copy of every solve, inside the loops that call it,
which XLA's loop passes then work through. With the constant end XLA folds them: h_stop's
program compiled in 8-12 s of CPU instead of 12-18 s (2026-12-25), and the default test run
took 7.0 min of CPU instead of 9.3-9.9. A multiple-shooting segment [zeta0, zeta1] (traced
ends) is shifted, not scaled: it runs over sigma = zeta - zeta1 + 1, from 1 - (zeta1 -
zeta0) to the constant end 1 (single shooting's end, with the same rounding near it), in
zeta's time unit. Mapped onto [0, 1] instead (the vector field scaled by the length),
diffrax's choice of the first step, which is not covariant under a change of scale, made a
thick fold's residual 170 times rougher in H (rounding: 2.5e-13 relative against 1.5e-15);
a shift leaves every step diffrax takes the same (the field does not depend on zeta) up to
the rounding of the times.
"""

import functools as ft
from collections.abc import Callable

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float

from ._model import vector_field
from ._options import Options


class JetState(eqx.Module):
    """State of the augmented ODE: the primal state and its derivatives."""

    y: Float[Array, " n"]  # (p, w/w_scale, q/w_scale[, v])
    first: Float[Array, "k n"] | None  # d y / d u_j
    second: Float[Array, "k n"] | None  # d^2 y / (d u_0 d u_j)


class Jet(eqx.Module):
    """The end state of one integration and its derivatives along the directions."""

    y: Float[Array, " n"]
    first: Float[Array, "k n"] | None
    second: Float[Array, "k n"] | None
    reached: Bool[Array, ""]  # integrated to the end without t reaching 0
    result: dfx.RESULTS  # diffrax's status (event_occurred where t reached 0)


def _field(velocity: bool):
    def f(zeta, y, args):
        """d(state)/dzeta, zeta = 1 - z/H (downwards)."""
        H, theta, params, w_scale = args
        dp, dw, dq, dv = vector_field(y[0], y[1], y[2], w_scale, theta, params)
        out = [dp, dw, dq] + ([dv] if velocity else [])
        return -H * jnp.stack(out)

    return f


def _augmented_rhs(problem: Callable, order: int, velocity: bool):
    """The vector field of `JetState` for inputs pi and directions U (rows)."""
    f = _field(velocity)

    def in_zeta(zeta, s: JetState, pi, U) -> JetState:
        def g(y, p):
            return f(zeta, y, problem(p)[1])

        dy = g(s.y, pi)
        if order == 0:
            return JetState(dy, None, None)

        def d1(Yj, uj):
            return jax.jvp(g, (s.y, pi), (Yj, uj))[1]

        dY = jax.vmap(d1)(s.first, U)
        if order == 1:
            return JetState(dy, dY, None)

        def d2(Yj, uj, Zj):
            inner = lambda y, p, Y: jax.jvp(g, (y, p), (Y, uj))[1]  # noqa: E731
            return jax.jvp(inner, (s.y, pi, Yj), (s.first[0], U[0], Zj))[1]

        dZ = jax.vmap(d2)(s.first, U, s.second)
        return JetState(dy, dY, dZ)

    def rhs(sigma, s: JetState, args):
        """d(state)/d sigma = length * d(state)/d zeta at zeta = origin + sigma * length."""
        pi, U, origin, length = args
        ds = in_zeta(origin + sigma * length, s, pi, U)
        return jax.tree_util.tree_map(lambda d: length * d, ds)

    return rhs


def _initial(problem: Callable, pi, U, order: int) -> JetState:
    y0 = lambda p: problem(p)[0]  # noqa: E731
    y = y0(pi)
    if order == 0:
        return JetState(y, None, None)
    first = jax.vmap(lambda u: jax.jvp(y0, (pi,), (u,))[1])(U)
    if order == 1:
        return JetState(y, first, None)
    d1 = lambda p, u: jax.jvp(y0, (p,), (u,))[1]  # noqa: E731
    d2 = lambda u, v: jax.jvp(lambda p: d1(p, u), (pi,), (v,))[1]  # noqa: E731
    second = jax.vmap(lambda u: d2(u, U[0]))(U)
    return JetState(y, first, second)


def _t_zero(zeta, s, args, **kwargs):
    return s.y[1] <= 0.0


def _controller(options: Options):
    return dfx.PIDController(
        rtol=options.rtol, atol=options.atol, norm=lambda s: optx.rms_norm(s.y)
    )


def _solve(problem, pi, U, zeta0, zeta1, options, order, saveat, velocity, adjoint, unit):
    """diffrax's solve of the augmented ODE from zeta0 to zeta1. Where `unit` (static: the
    interval is single shooting's [0, 1], given as constants), over the constant interval
    itself (the `_kernel` docstring says why), else over [zeta0, zeta1] (a segment); the
    vector field is written for sigma = (zeta - origin) / length."""
    # Inputs that are not finite (a lane masked with NaN, an invalid lane) integrate over
    # no interval: under `vmap` such a lane's steps, all rejected, ran to `max_steps` in
    # lock-step with the others (a thick state's continuation beside a thin lane masked
    # with NaN: 20 s instead of 0.2 s after compilation). Over the constant interval its
    # length is 0 instead, from finite stand-in inputs (its state stays put, each step
    # accepted); `_as_if_not_integrated` gives such a lane its start.
    # A segment runs over sigma = zeta - zeta1 + 1 in [1 - (zeta1 - zeta0), 1]: its end is the
    # constant 1 (the `_kernel` docstring says why), its time unit zeta's, so diffrax chooses
    # the same steps as over [zeta0, zeta1] (the field does not depend on zeta) up to rounding.
    finite = jnp.all(jnp.isfinite(pi))
    if unit:
        t0, t1, origin, length = 0.0, 1.0, 0.0, jnp.where(finite, 1.0, 0.0)
        pi = jnp.where(jnp.isfinite(pi), pi, 0.0)
    else:
        t0 = jnp.where(finite, 1.0 - (zeta1 - zeta0), 1.0)
        t1, origin, length = 1.0, zeta1 - 1.0, 1.0
    return dfx.diffeqsolve(
        dfx.ODETerm(_augmented_rhs(problem, order, velocity)),
        options.solver,
        t0=t0,
        t1=t1,
        dt0=None,
        y0=_initial(problem, pi, U, order),
        args=(pi, U, jnp.asarray(origin, float), jnp.asarray(length, float)),
        saveat=saveat,
        stepsize_controller=_controller(options),
        event=dfx.Event(_t_zero),
        max_steps=options.max_steps,
        adjoint=dfx.ForwardMode() if adjoint is None else adjoint,
        throw=False,
    )


def _as_if_not_integrated(state, problem, pi, U, order):
    """`state` where the inputs `pi` are finite, else the start from `pi` itself (what an
    integration over no interval gives), broadcast over `state`'s leading axes."""
    finite = jnp.all(jnp.isfinite(pi))
    start = _initial(problem, pi, U, order)
    return jax.tree_util.tree_map(
        lambda a, b: jnp.where(finite, a, jnp.broadcast_to(b, a.shape)), state, start
    )


def _is_unit(zeta0, zeta1) -> bool:
    """Whether the interval is the constants 0 and 1 (single shooting's)."""
    constants = all(isinstance(z, (int, float)) for z in (zeta0, zeta1))
    return constants and zeta0 == 0.0 and zeta1 == 1.0


def integrate(problem, pi, U, zeta0, zeta1, options, *, order, velocity=False, adjoint=None):
    """`_integrate`, over single shooting's constant interval where zeta0 and zeta1 are the
    Python numbers 0 and 1, else over the traced [zeta0, zeta1]."""
    unit = _is_unit(zeta0, zeta1)
    return _integrate(
        problem, pi, U, zeta0, zeta1, options,
        order=order, velocity=velocity, adjoint=adjoint, unit=unit,
    )  # fmt: skip


@ft.partial(
    jax.jit, static_argnames=("problem", "options", "order", "velocity", "adjoint", "unit")
)
def _integrate(
    problem: Callable,
    pi: Float[Array, " m"],
    U: Float[Array, "k m"] | None,
    zeta0,
    zeta1,
    options: Options,
    *,
    order: int,
    velocity: bool = False,
    adjoint: dfx.AbstractAdjoint | None = None,
    unit: bool = False,
) -> Jet:
    """Integrate the problem `problem(pi) -> (y0, (H, theta, params, w_scale))` over zeta in
    [zeta0, zeta1] with the derivatives of `order` (0, 1 or 2) along the rows of U; returns
    the `Jet` of the end state.

    `problem` must be hashable (an `eqx.Module` with static fields): the function is jitted
    on its own, so that every call site with the same static configuration shares one
    trace. No host callback is compiled (diffrax's `throw=False`), so programs that call it
    can be stored in JAX's persistent compilation cache.
    """
    if order not in (0, 1, 2):
        raise ValueError(f"order must be 0, 1 or 2, got {order}")
    if order != 0 and U is None:
        raise ValueError("derivatives need directions U")
    saveat = dfx.SaveAt(t1=True)
    sol = _solve(problem, pi, U, zeta0, zeta1, options, order, saveat, velocity, adjoint, unit)
    end = jax.tree_util.tree_map(lambda a: a[-1], sol.ys)
    if unit:  # (a segment's lane with non-finite inputs integrated over no interval)
        end = _as_if_not_integrated(end, problem, pi, U, order)
    # (not finite inputs, integrated over no interval by `_solve`: reported as the steps
    # exhausted, as they were when such a lane ran on to `max_steps`)
    finite = jnp.all(jnp.isfinite(pi))
    result = dfx.RESULTS.where(finite, sol.result, dfx.RESULTS.max_steps_reached)
    return Jet(
        y=end.y,
        first=end.first,
        second=end.second,
        reached=result == dfx.RESULTS.successful,
        result=result,
    )


@ft.partial(jax.jit, static_argnames=("problem", "options", "velocity", "adjoint"))
def sample(
    problem: Callable,
    pi: Float[Array, " m"],
    options: Options,
    ts: Float[Array, " n_save"],
    *,
    velocity: bool = False,
    adjoint: dfx.AbstractAdjoint | None = None,
) -> Float[Array, "n_save n"]:
    """The primal state at the points `ts` of zeta in [0, 1], from the solver's dense
    output (the same interpolant `SaveAt(ts=...)` uses; `SaveAt(ts=...)` itself would
    compile host callbacks that check the save times, and programs with host callbacks are
    not stored in JAX's persistent cache). Past an early stop the last state is held."""
    saveat = dfx.SaveAt(dense=True, t1=True)
    sol = _solve(problem, pi, None, 0.0, 1.0, options, 0, saveat, velocity, adjoint, True)
    t_end = sol.ts[-1]  # (sigma = zeta over [0, 1])
    states = jax.vmap(lambda t: sol.evaluate(jnp.minimum(t, t_end)))(ts)
    return _as_if_not_integrated(states, problem, pi, None, 0).y


@ft.partial(jax.jit, static_argnames=("problem", "options", "velocity"))
def sample_jet(
    problem: Callable,
    pi: Float[Array, " m"],
    U: Float[Array, "k m"],
    options: Options,
    ts: Float[Array, " n_save"],
    *,
    velocity: bool = False,
) -> JetState:
    """`sample` with the first derivatives along the rows of U: the `JetState` at each of
    `ts` (`first` of shape (n_save, k, n)), from the dense output of the augmented ODE."""
    saveat = dfx.SaveAt(dense=True, t1=True)
    sol = _solve(problem, pi, U, 0.0, 1.0, options, 1, saveat, velocity, None, True)
    t_end = sol.ts[-1]  # (sigma = zeta over [0, 1])
    states = jax.vmap(lambda t: sol.evaluate(jnp.minimum(t, t_end)))(ts)
    return _as_if_not_integrated(states, problem, pi, U, 1)
