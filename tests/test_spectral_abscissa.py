"""The spectral abscissa from matrix products (`_spectral_abscissa`), which decides every
state's stability, against LAPACK's non-symmetric eigensolver (`scipy.linalg.eigvals`):
on the oracle's own stability matrices (another discretisation than jaxchute's, built by
numpy) and on matrices with a known spectrum that reach each of its three readings."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import eigvals

from jaxchute._spectral_abscissa import spectral_abscissa

_abscissa = jax.jit(jax.vmap(spectral_abscissa))
FITTED = dict(a=3.075, b=0.3443, beta=2.565, alpha0=0.05, z0=0.116)  # fits/ (Pouliquen)

# (parameters, H, theta in deg, tH): steady states near roots found by the oracle, each
# leading eigenvalue real or a complex pair, stable or not; the matrix of a nearby tH is as
# good a test of the linear algebra as the matrix at the root
STATES = [
    (oracle.PAPER, 40.0, 22.5, 0.0915287),  # unstable, real
    (oracle.PAPER, 40.0, 22.5, 1.2201340),  # unstable, real, 0.12
    (oracle.PAPER, 40.0, 22.5, 1.6813518),  # stable, a complex pair
    (oracle.PAPER, 20.0, 21.5, 0.4840728),  # unstable
    (oracle.PAPER, 20.0, 21.5, 1.1593808),  # stable, a pair 0.04 off the real axis
    (oracle.PAPER, 5.0, 30.0, 1.1806766),  # stable, thin, stiff (|lambda| to 1e6)
    (FITTED, 40.0, 22.3, 0.7343178),  # unstable, three eigenvalues > 0
    (FITTED, 40.0, 22.3, 0.7369752),  # stable, a complex pair
    (FITTED, 80.0, 22.1, 0.6),  # thick: a crowded spectrum
]


def _leading(M):
    return float(np.max(np.real(eigvals(M))))


def test_matches_lapack_on_the_oracles_stability_matrices():
    Ms = np.stack(
        [oracle.stability_matrix(tH, H, math.radians(th), par, n=127) for par, H, th, tH in STATES]
    )
    got = _abscissa(jnp.asarray(Ms))
    expected = np.array([_leading(M) for M in Ms])
    assert np.all(np.isfinite(expected)) and len(set(np.sign(expected))) == 2
    # geev's own accuracy on these matrices: eps * ||M||_1 (up to 1e6 here)
    scale = np.max(np.sum(np.abs(Ms), axis=1), axis=1)
    np.testing.assert_allclose(np.asarray(got.value), expected, rtol=0, atol=1e-14 * scale.max())
    assert set(np.asarray(got.subspace).tolist()) == {1, 2}  # both exact readings are used


def _with_spectrum(blocks, seed=0):
    """A non-normal matrix V D V^-1 whose spectrum is that of the block-diagonal D."""
    n = sum(b.shape[0] for b in blocks)
    D = np.zeros((n, n))
    i = 0
    for b in blocks:
        D[i : i + b.shape[0], i : i + b.shape[0]] = b
        i += b.shape[0]
    rng = np.random.default_rng(seed)
    V = np.eye(n) + 0.3 * rng.standard_normal((n, n)) / math.sqrt(n)
    return V @ D @ np.linalg.inv(V)


def _pair(alpha, omega):
    return np.array([[alpha, omega], [-omega, alpha]])


def _stiff(leading, n=64):
    """Diffusion-like eigenvalues down to -1e6 (one matrix size: one compilation)."""
    return [np.diag(-np.geomspace(1.0, 1e6, n - sum(b.shape[0] for b in leading)))]


@pytest.mark.parametrize(
    "leading, expected, subspace, atol",
    [
        ([np.diag([0.3, -0.2])], 0.3, 1, 1e-9),  # a real eigenvalue
        ([_pair(-0.26, 0.04), np.diag([-0.27])], -0.26, 2, 1e-9),  # a complex pair
        # two real ones 1e-5 apart (1/horizon): their line is not yet apart, their plane is
        ([np.diag([1e-3, 1e-3 - 1e-5])], 1e-3, 2, 1e-9),
        # a complex pair and a real eigenvalue within 1/horizon: no invariant line or plane,
        # the growth rate (accurate to about log(cond)/horizon)
        ([_pair(-0.5, 0.3), np.diag([-0.5 - 1e-9])], -0.5, 0, 1e-4),
    ],
)
def test_each_reading_against_a_known_spectrum(leading, expected, subspace, atol):
    M = _with_spectrum(leading + _stiff(leading))
    got = _abscissa(jnp.asarray(M)[None])
    assert int(got.subspace[0]) == subspace
    assert abs(float(got.value[0]) - expected) <= atol
    assert abs(_leading(M) - expected) <= 1e-8  # the construction itself


_sign = jax.jit(jax.vmap(lambda M: spectral_abscissa(M, sign_only=True)))


def test_sign_only_decides_as_lapack_with_a_bound_or_an_eigenvalue():
    """`sign_only` (phase diagrams, fold sweeps) stops at the first squaring where the sign
    is certain: its value is then an upper bound where stable (never below the abscissa)
    and one of M's eigenvalues where unstable. On the oracle's matrices and on known
    spectra that reach each way out: a stable pair 1e-9 apart (no invariant line or plane:
    only the bound decides), an unstable complex pair (the plane at the horizon), an
    unstable real eigenvalue below a complex pair (the leading eigenvalue is not needed)."""
    known = [
        _with_spectrum([np.diag([-0.3, -0.3 - 1e-9])] + _stiff([np.eye(2)], n=128)),
        _with_spectrum([_pair(0.05, 0.4)] + _stiff([np.eye(2)], n=128)),
        _with_spectrum([_pair(0.6, 0.2), np.diag([0.5])] + _stiff([np.eye(3)], n=128)),
    ]
    oracle_ms = [
        oracle.stability_matrix(tH, H, math.radians(th), par, n=127) for par, H, th, tH in STATES
    ]
    Ms = np.stack(oracle_ms + known)
    got = _sign(jnp.asarray(Ms))
    value, subspace = np.asarray(got.value), np.asarray(got.subspace)
    for M, v, s in zip(Ms, value, subspace, strict=True):
        spectrum = eigvals(M)
        leading = float(np.max(spectrum.real))
        assert np.sign(v) == np.sign(leading), (v, leading)
        scale = np.sum(np.abs(M), axis=0).max()
        if leading < 0:
            assert s == -1 and leading <= v < 0, (s, v, leading)
        else:  # an eigenvalue's real part, to its Ritz vector's residual (tol ||M||_1)
            assert np.min(np.abs(spectrum.real - v)) <= 1e-12 * scale, (v, spectrum[:4])
    assert -1 in subspace and 1 in subspace and 2 in subspace


_sign_one = jax.jit(lambda M: spectral_abscissa(M, sign_only=True))


@settings(max_examples=60, deadline=None)
@given(
    leading=st.floats(1e-4, 3.0) | st.floats(-3.0, -1e-4),
    omega=st.sampled_from([0.0, 0.0, 0.05, 1.0, 20.0]),
    second=st.floats(-3.0, 3.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_sign_only_verdict_on_random_non_normal_spectra(leading, omega, second, seed):
    """Random non-normal matrices V D V^-1 (32 x 32: one compilation) with a real or complex
    leading eigenvalue 1e-4 to 3 either side of zero, a second eigenvalue anywhere below
    it and a stiff tail to -1e4: the verdict is eigvals' sign, a stable value is an upper
    bound of the abscissa and an unstable one an eigenvalue (to its Ritz residual's reach).
    Its first run found a complex pair at 1 +- 0.05i beside a real 1 - 1e-6, where the
    Ritz value lay 7.9e-6 from every eigenvalue: the unstable margin is 1e-6 ||M||_1."""
    second = min(second, leading - 1e-6)
    lead = _pair(leading, omega) if omega > 0 else np.diag([leading])
    blocks = [lead, np.diag([second])]
    k = sum(b.shape[0] for b in blocks)
    blocks.append(np.diag(-np.geomspace(3.5, 1e4, 32 - k)))
    M = _with_spectrum(blocks, seed=seed)
    got = _sign_one(jnp.asarray(M))
    value, spectrum = float(got.value), eigvals(M)
    abscissa = float(np.max(spectrum.real))
    assert np.sign(value) == np.sign(abscissa), (value, abscissa)
    if abscissa < 0:
        assert abscissa - 1e-9 <= value < 0
    else:  # to the reach of its Ritz residual (sqrt(tol) ||M||_1 at a nearly defective pair)
        scale = np.sum(np.abs(M), axis=0).max()
        assert np.min(np.abs(spectrum.real - value)) <= 1e-6 * scale, (value, spectrum[:4])
