r"""The spectral abscissa (largest real part of the spectrum) of a real square matrix,
from matrix products alone.

Why not `jnp.linalg.eigvals`: JAX has no accelerator kernel for the non-symmetric
eigenproblem (LAPACK's `geev` runs on the host), and the stability of every root of a
phase-diagram batch needs one. Matrix products run wherever JAX runs, batch under `vmap`,
and on this problem cost about what `geev` costs on a CPU (3 ms for 128 cells).

How. The stability matrices are stiff: diffusion puts eigenvalues down to $-10^6$, while
the ones that decide stability are $O(1)$. $e^{TM}$ ranks every eigenvalue by its real part
and crushes the stiff ones, so

1. $E_0 = p(\tau M)$, the degree-4 Taylor polynomial of $e^{\tau M}$ at $\tau = 1/(4\|M\|_1)$.
   It is a polynomial of $M$: its eigenvectors are exactly $M$'s, and on the disc
   $|\tau\lambda| \le 1/4$ it orders them by real part as $e^{\tau M}$ does;
2. $E \leftarrow E^2/\|E^2\|_1$ until $T = 2^k\tau \ge$ `horizon`: $E \propto e^{TM}$, whose
   range is the dominant invariant subspace (one real eigenvector, or the plane of a
   complex pair, once $e^{-T\,\mathrm{gap}}$ is negligible);
3. the eigenvalue is read from $M$ itself on that subspace (Rayleigh-Ritz), so its accuracy
   is that of $M$'s entries, not of the exponential: on the plane of two starts ($2\times 2$,
   closed form) where it is invariant (a complex pair, or two real eigenvalues closer than
   $e^{TM}$ can part), else on one vector where that is ($\|Mq - \mu q\|$ negligible);
4. if neither subspace is invariant (two leading eigenvalues closer than $1/T$), the growth
   rate $\log\|e^{TM}\|_1 / T$, accurate to about $\log(\mathrm{cond})/T \approx 10^{-5}$.

Checked against `numpy.linalg.eigvals` on 175 steady states (thin and thick layers, the
paper's and fitted parameters, stable and unstable, real and complex leading eigenvalues):
at most 6e-10 apart, the accuracy of `geev` itself on these matrices (eps times their norm)
(`python benchmarks/spectral_abscissa_check.py`).
"""

import equinox as eqx
import jax
import jax.numpy as jnp


class _Squaring(eqx.Module):
    """E = e^{TM} / exp(log_norm), with ||E||_1 = 1; `settled`: how many squarings ago the
    dominant subspace was first found invariant (0 while it is not)."""

    E: jax.Array
    log_norm: jax.Array
    T: jax.Array
    settled: jax.Array


class Abscissa(eqx.Module):
    """The spectral abscissa and how it was read: `subspace` 1 (a real eigenvector),
    2 (a plane: a complex pair or two close eigenvalues) or 0 (the growth rate)."""

    value: jax.Array
    subspace: jax.Array


# Squarings kept after the dominant subspace is first found invariant: each squares what
# is left of the other eigenvectors in it (from the Ritz test's 1e-12 of ||M||_1 to below
# rounding), so the Ritz value is read as at the horizon.
_EXTRA_SQUARINGS = 4
# T from which the test runs: it costs about half a squaring (small products, each with its
# own overhead), and before T ~ 1 no O(1) gap has parted the leading eigenvalue from the
# next (the stiff ones die by T ~ 1e-3, at 1/||M||_1 ~ 1e-4).
_SETTLE_FROM = 1.0


def _norm1(A):
    return jnp.max(jnp.sum(jnp.abs(A), axis=-2))


def _exponential(M, horizon, tol) -> _Squaring:
    """e^{TM} by squaring, until T reaches `horizon` or the dominant subspace has been
    invariant for `_EXTRA_SQUARINGS` squarings (tested from T = `_SETTLE_FROM` on: a few
    matrix-vector products; at the states of the phase diagram it settles at T of 15 to
    60, 10 to 13 squarings before T = 1e5)."""
    n = M.shape[0]
    tau = 0.25 / jnp.maximum(_norm1(M), jnp.finfo(M.dtype).tiny)
    A, eye = tau * M, jnp.eye(n, dtype=M.dtype)
    E = eye + A @ (eye + A @ (eye + A @ (eye + A / 4) / 3) / 2)
    c = _norm1(E)

    def body(s: _Squaring) -> _Squaring:
        E2 = s.E @ s.E
        c2 = _norm1(E2)
        E2 = E2 / c2
        invariant = jax.lax.cond(
            2 * s.T >= _SETTLE_FROM,
            lambda: _readout(E2, M, tol).subspace > 0,
            lambda: jnp.asarray(False),
        )
        settled = jnp.where(invariant, s.settled + 1, 0)
        return _Squaring(E2, 2 * s.log_norm + jnp.log(c2), 2 * s.T, settled)

    def cond(s: _Squaring):
        return (s.T < horizon) & (s.settled <= _EXTRA_SQUARINGS)

    return jax.lax.while_loop(cond, body, _Squaring(E / c, jnp.log(c), tau, jnp.asarray(0)))


def _largest_root_real_part(R):
    """max Re of the eigenvalues of a 2x2 real matrix."""
    half_trace = 0.5 * (R[0, 0] + R[1, 1])
    disc = half_trace**2 - (R[0, 0] * R[1, 1] - R[0, 1] * R[1, 0])
    return half_trace + jnp.sqrt(jnp.maximum(disc, 0.0))


def _readout(E, M, tol) -> Abscissa:
    """The eigenvalue read from M on the range of E (Rayleigh-Ritz): on the plane of two
    starts where it is invariant, else on one vector where that is; `subspace` 0 where
    neither is (`value` is then NaN)."""
    n = M.shape[0]
    zeta = (jnp.arange(n, dtype=M.dtype) + 0.5) / n
    Y = E @ jnp.stack([1.0 + zeta, jnp.cos(3.0 * zeta)], axis=1)  # two generic starts
    q1 = Y[:, 0] / jnp.linalg.norm(Y[:, 0])
    v = Y[:, 1] - (q1 @ Y[:, 1]) * q1
    v_norm = jnp.linalg.norm(v)
    Q = jnp.stack([q1, v / jnp.where(v_norm > 0, v_norm, 1.0)], axis=1)
    ritz = Q.T @ M @ Q
    # a plane first (a complex pair, or two real eigenvalues too close for e^{TM} to part),
    # where the second start keeps a direction of its own
    two = (v_norm > 1e-6 * jnp.linalg.norm(Y[:, 1])) & (
        jnp.linalg.norm(M @ Q - Q @ ritz) <= tol * _norm1(M)
    )
    mu1 = q1 @ (M @ q1)
    one = ~two & (jnp.linalg.norm(M @ q1 - mu1 * q1) <= tol * _norm1(M))
    value = jnp.where(two, _largest_root_real_part(ritz), jnp.where(one, mu1, jnp.nan))
    return Abscissa(value=value, subspace=jnp.where(two, 2, jnp.where(one, 1, 0)))


def spectral_abscissa(M, horizon: float = 1e5, tol: float = 1e-12) -> Abscissa:
    """max Re(lambda) over the eigenvalues of the square matrix `M` (no derivatives).

    `horizon`: the longest time T of e^{TM}; `tol`: a Ritz residual below `tol * ||M||_1`
    counts as an invariant subspace."""
    M = jax.lax.stop_gradient(M)
    s = _exponential(M, horizon, tol)
    r = _readout(s.E, M, tol)
    growth = s.log_norm / s.T
    return Abscissa(value=jnp.where(r.subspace > 0, r.value, growth), subspace=r.subspace)
