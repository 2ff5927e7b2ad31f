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

Where only the sign is needed (is this state stable?), `sign_only` stops the squarings as
soon as it is certain: on the states of this problem after 19.5 of 32 squarings on average,
a stable root (H = 5 to 80, the paper's and fitted parameters) after 13-18 of 27-38:
- stable: $\log\|E\|_1 / T$ bounds every $\log|p(\tau\lambda)|/\tau$ from above at every
  $T$ (a norm bounds the spectral radius), so once it is below $-\delta$ every eigenvalue
  lies left of $-\delta$, whatever the start vectors and however close the eigenvalues;
- unstable: a Ritz vector $q$ of $E$ with $\|Mq - \mu q\| = r \le$ `tol` $\|M\|_1$ and
  $\mu > \delta_u$ is an eigenvector of a matrix within $r$ of $M$, with an eigenvalue
  right of zero: maybe not the leading one, which is why only the sign is certain there.
  How far $\mu$ can lie from $M$'s own eigenvalues depends on how far from normal $M$ is:
  $r$ times the eigenvector condition for a simple eigenvalue, but $\sqrt{r\|M\|}$ for a
  nearly defective pair ($7.9\times10^{-6}$ from every eigenvalue at a complex pair and a
  real eigenvalue within $10^{-6}$ of it, found by the property test). So
  $\delta_u = 10^{-6}\|M\|_1$ (that square root at the largest $r$); unstable states
  with a smaller leading eigenvalue run to the horizon.
$\delta = 10^{-10}\|M\|_1$, above the rounding of $\log\|E\|_1 / T$ (about $10^{-13}
\|M\|_1$). Both readings rank eigenvalues by $|p(\tau\lambda)|$, which differs from
$e^{\tau\lambda}$ by $|\tau\lambda|^5/120$: the full readout shares that limit (an
eigenvalue within it of the imaginary axis, with $|\lambda|$ near $\|M\|_1$, is ranked as
slightly stable). States left undecided (a complex pair that is unstable, an eigenvalue
within $\delta$ of zero) run to the horizon and are read as above.

Checked against `numpy.linalg.eigvals` on 179 steady states (thin and thick layers, the
paper's and fitted parameters, stable and unstable, real and complex leading eigenvalues):
at most 4.5e-10 apart, the accuracy of `geev` itself on these matrices (eps times their
norm); with `sign_only`, no verdict differs from eigvals' sign, at 19.5 squarings instead of
32 on average (`python benchmarks/spectral_abscissa_check.py`).
"""

import equinox as eqx
import jax
import jax.numpy as jnp


class _Squaring(eqx.Module):
    """E = e^{TM} / exp(log_norm), with ||E||_1 = 1; `decided`: the sign of the abscissa is
    already certain (`sign_only`)."""

    E: jax.Array
    log_norm: jax.Array
    T: jax.Array
    decided: jax.Array


class Abscissa(eqx.Module):
    """The spectral abscissa and how it was read: `subspace` 1 (a real eigenvector),
    2 (a plane: a complex pair or two close eigenvalues), 0 (the growth rate) or, with
    `sign_only`, -1 (an upper bound below zero: stable)."""

    value: jax.Array
    subspace: jax.Array


def _norm1(A):
    return jnp.max(jnp.sum(jnp.abs(A), axis=-2))


def _starts(n, dtype):
    """Two generic start vectors (columns) for the dominant subspace."""
    zeta = (jnp.arange(n, dtype=dtype) + 0.5) / n
    return jnp.stack([1.0 + zeta, jnp.cos(3.0 * zeta)], axis=1)


def _margin(M):
    """delta of `sign_only`'s stable bound: above the rounding of log||E||_1 / T."""
    return 1e-10 * _norm1(M)


def _unstable_margin(M):
    """delta_u of `sign_only`'s unstable Ritz value: beyond sqrt(tol) ||M||_1, the reach of
    a Ritz residual of tol ||M||_1 at a nearly defective pair (module docstring)."""
    return 1e-6 * _norm1(M)


def _sign_is_certain(M, E, log_norm, T, tol):
    """The stable bound or the unstable Ritz vector of `sign_only` (module docstring)."""
    y = E @ _starts(M.shape[0], M.dtype)[:, 0]
    q = y / jnp.linalg.norm(y)
    Mq = M @ q
    mu = q @ Mq
    residual_small = jnp.linalg.norm(Mq - mu * q) <= tol * _norm1(M)
    unstable = residual_small & (mu > _unstable_margin(M))
    return (log_norm < -_margin(M) * T) | unstable


def _exponential(M, horizon, tol, sign_only) -> _Squaring:
    n = M.shape[0]
    tau = 0.25 / jnp.maximum(_norm1(M), jnp.finfo(M.dtype).tiny)
    A, eye = tau * M, jnp.eye(n, dtype=M.dtype)
    E = eye + A @ (eye + A @ (eye + A @ (eye + A / 4) / 3) / 2)
    c = _norm1(E)

    def squared(E, log_norm, T):
        decided = _sign_is_certain(M, E, log_norm, T, tol) if sign_only else jnp.asarray(False)
        return _Squaring(E, log_norm, T, decided)

    def body(s: _Squaring) -> _Squaring:
        E2 = s.E @ s.E
        c2 = _norm1(E2)
        return squared(E2 / c2, 2 * s.log_norm + jnp.log(c2), 2 * s.T)

    def cond(s: _Squaring):
        return (s.T < horizon) & ~s.decided

    return jax.lax.while_loop(cond, body, squared(E / c, jnp.log(c), tau))


def _largest_root_real_part(R):
    """max Re of the eigenvalues of a 2x2 real matrix."""
    half_trace = 0.5 * (R[0, 0] + R[1, 1])
    disc = half_trace**2 - (R[0, 0] * R[1, 1] - R[0, 1] * R[1, 0])
    return half_trace + jnp.sqrt(jnp.maximum(disc, 0.0))


def spectral_abscissa(
    M, horizon: float = 1e5, tol: float = 1e-12, sign_only: bool = False
) -> Abscissa:
    """max Re(lambda) over the eigenvalues of the square matrix `M` (no derivatives).

    `horizon`: the time T of e^{TM}; `tol`: a Ritz residual below `tol * ||M||_1` counts as
    an invariant subspace. With `sign_only` (static) only the sign of `value` is the
    abscissa's (stop as soon as it is certain, see the module docstring): where stable, a
    negative upper bound (subspace -1); where unstable, an eigenvalue right of zero, not
    necessarily the largest."""
    M = jax.lax.stop_gradient(M)
    s = _exponential(M, horizon, tol, sign_only)
    Y = s.E @ _starts(M.shape[0], M.dtype)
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
    growth = s.log_norm / s.T
    value = jnp.where(two, _largest_root_real_part(ritz), jnp.where(one, mu1, growth))
    subspace = jnp.where(two, 2, jnp.where(one, 1, 0))
    if sign_only:  # the stable bound, where it decided (checked first: it needs no subspace)
        bound = s.log_norm < -_margin(M) * s.T
        value, subspace = jnp.where(bound, growth, value), jnp.where(bound, -1, subspace)
    return Abscissa(value=value, subspace=subspace)
