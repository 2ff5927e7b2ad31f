"""The spectral abscissa from matrix products (`_spectral_abscissa`) against LAPACK's
non-symmetric eigensolver on the stability matrices of many steady states.

    python benchmarks/spectral_abscissa_check.py      # about 4 minutes on 2 cores

Every steady state of `flowing_states` at 35 points: 10 chosen (thin and thick layers,
the paper's parameters and those of the fit of Pouliquen & Forterre's law with all four
parameters free) and 25 random ones (seed 1: H 3-80, theta 21.3-30 deg). For each, the
largest real part of the spectrum of its stability matrix by `spectral_abscissa` and by
`numpy.linalg.eigvals`, and which reading the abscissa used (1: a line, 2: a plane,
0: the growth rate). Prints the worst difference and the counts; and the same for
`sign_only` (the stability verdict alone, as phase diagrams and fold sweeps ask it): the
verdicts that differ from LAPACK's sign, and the squarings of both ways. Then `sign_only`
on 1500 random non-normal 32 x 32 matrices V D V^-1 (seed 123) whose leading eigenvalues
cluster: a real or complex leading eigenvalue 1e-4 to 3 either side of zero, a real one
1e-9 to 3 below it, in 30 % of them a complex pair between, and a stiff tail to -1e4:
wrong signs, and how far an unstable value lies from every eigenvalue (over ||M||_1).
"""

import collections
import pathlib
import sys

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute import _stability  # noqa: E402
from jaxchute._options import Options  # noqa: E402
from jaxchute._spectral_abscissa import _exponential, _norm1, spectral_abscissa  # noqa: E402

PAPER = jc.Params()
FITTED = jc.Params(a=3.075, b=0.3443, beta=2.565, z0=0.116)
CHOSEN = [
    (PAPER, 40.0, 22.5), (PAPER, 10.0, 25.0), (PAPER, 20.0, 21.5), (FITTED, 30.0, 22.5),
    (FITTED, 40.0, 22.3), (PAPER, 5.0, 30.0), (PAPER, 2.0, 35.0), (FITTED, 80.0, 22.1),
    (PAPER, 80.0, 21.5), (PAPER, 60.0, 23.0),
]  # fmt: skip


def main():
    rng = np.random.default_rng(1)
    cases = list(CHOSEN)
    for _ in range(25):
        params = PAPER if rng.random() < 0.5 else FITTED
        cases.append((params, float(rng.uniform(3, 80)), float(rng.uniform(21.3, 30))))
    abscissa = jax.jit(spectral_abscissa)
    sign = jax.jit(lambda M: spectral_abscissa(M, sign_only=True))
    squarings = jax.jit(  # log2(T / tau): the squarings of the full readout and of sign_only
        lambda M: [jnp.log2(_exponential(M, 1e5, 1e-12, s).T * 4 * _norm1(M)) for s in (0, 1)]
    )
    worst, readings, n = 0.0, collections.Counter(), 0
    wrong_sign, counts = 0, []
    for params, H, theta in cases:
        states = jc.flowing_states(H, theta, params, throw=False)
        th = np.deg2rad(theta)
        for tH in np.asarray(states.tH)[np.isfinite(np.asarray(states.tH))]:
            t = _stability.steady_temperature_on_cells(np.log(tH), H, th, params, Options())
            M = _stability.stability_matrix_on_cells(t, H, th, params)
            reference = float(np.max(np.real(np.linalg.eigvals(np.asarray(M)))))
            got = abscissa(M)
            worst = max(worst, abs(float(got.value) - reference))
            readings[int(got.subspace)] += 1
            wrong_sign += int(np.sign(float(sign(M).value)) != np.sign(reference))
            counts.append([float(k) for k in squarings(M)])
            n += 1
    print(f"{n} steady states; largest |abscissa - eigvals| = {worst:.1e}")
    print(f"readings: {dict(sorted(readings.items()))} (1: a line, 2: a plane, 0: growth)")
    full, decided = np.round(np.array(counts)).T
    print(
        f"sign_only: {wrong_sign} of {n} signs differ from eigvals'; squarings "
        f"{full.mean():.1f} (full readout) -> {decided.mean():.1f} on average, "
        f"{(decided / full).max():.2f} of the full count at most"
    )


def clustered(n_cases=1500, seed=123):
    # the construction of the tests' known spectra (tests/test_spectral_abscissa.py)
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
    from test_spectral_abscissa import _pair, _with_spectrum  # noqa: PLC0415

    rng = np.random.default_rng(seed)
    Ms = []
    for _ in range(n_cases):
        lead = float(rng.choice([-1, 1]) * 10 ** rng.uniform(-4, 0.5))
        omega = float(rng.choice([0, 0, 1e-3, 0.05, 1, 20]))
        gap = 10 ** rng.uniform(-9, 0.5)
        blocks = [_pair(lead, omega) if omega > 0 else np.diag([lead]), np.diag([lead - gap])]
        if rng.random() < 0.3:
            blocks.append(_pair(lead - gap * rng.random(), float(rng.uniform(0, 2))))
        k = sum(b.shape[0] for b in blocks)
        blocks.append(np.diag(-np.geomspace(3.5, 1e4, 32 - k)))
        Ms.append(_with_spectrum(blocks, seed=int(rng.integers(1 << 30))))
    Ms = np.stack(Ms)
    got = jax.jit(jax.vmap(lambda M: spectral_abscissa(M, sign_only=True)))(jnp.asarray(Ms))
    wrong, reach = 0, 0.0
    for M, value in zip(Ms, np.asarray(got.value)):
        spectrum = np.linalg.eigvals(M)
        abscissa = spectrum.real.max()
        wrong += int(np.sign(value) != np.sign(abscissa))
        if abscissa > 0:
            distance = np.min(np.abs(spectrum.real - value))
            reach = max(reach, distance / np.abs(M).sum(axis=0).max())
    print(
        f"sign_only on {n_cases} clustered random spectra: {wrong} wrong signs; an unstable "
        f"value at most {reach:.1e} ||M||_1 from every eigenvalue's real part"
    )


if __name__ == "__main__":
    main()
    clustered()
