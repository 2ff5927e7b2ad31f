"""The census's and the phase diagram's answers at fixed points, to compare two checkouts
bit by bit, and (with `--time`) the per-point time of 64 random thin phase-diagram points.

    PYTHONPATH=/path/to/checkout python benchmarks/census_answers.py OUT.json [--time]
    python benchmarks/census_answers.py --compare OLD.json NEW.json

The points: 37 `flowing_states` calls (thin and thick layers, the paper's and both fitted
parameter sets, the pairs 1e-8 and 1e-6 above the fold at 22 deg, 30 random points) and
104 phase-diagram points (three parameter sets, with and without the second look, and 8 in
lanes of four). Not a test: nothing here asserts a time.
"""

import json
import sys
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import jaxchute as jc  # noqa: E402

FITTED = [
    jc.Params(),
    jc.Params(a=4.704, b=0.5872, beta=2.488, alpha0=0.05, z0=0.1068),
    jc.Params(a=3.075, b=0.3443, beta=2.565, alpha0=0.05, z0=0.116),
]
H_FOLD_22 = 10.5676174088  # H_stop(22 deg) at the paper's parameters


def _arrays(*xs):
    return [np.asarray(x).tolist() for x in xs]


def _states():
    rng = np.random.default_rng(0)
    points = [(40.0, 22.5, 0), (5.0, 21.0, 0), (H_FOLD_22 * (1 + 1e-8), 22.0, 0)]
    points += [(H_FOLD_22 * (1 + 1e-6), 22.0, 0), (300.0, 22.0, 0), (30.0, 26.0, 1)]
    points += [(50.0, 25.0, 2)]
    points += [
        (float(np.exp(rng.uniform(np.log(2), np.log(80)))), float(rng.uniform(20, 32)), int(k))
        for k in rng.integers(3, size=30)
    ]
    out = []
    for H, th, k in points:
        s = jc.flowing_states(H, th, FITTED[k], throw=False)
        out.append(_arrays(s.tH, s.stable, s.max_eigenvalue, s.residual, s.slope, s.result._value))
    return out


def _phase_diagrams():
    rng = np.random.default_rng(1)
    out = []
    for k, p in enumerate(FITTED):
        H = np.exp(rng.uniform(np.log(2), np.log(80), 16))
        th = rng.uniform(20, 32, 16)
        if k == 0:
            H[:3], th[:3] = [H_FOLD_22 * (1 + 1e-8), H_FOLD_22 * (1 + 1e-6), 300.0], 22.0
        for look in (False, True):
            pd = jc.phase_diagram(jnp.asarray(H), jnp.asarray(th), p, second_look=look)
            out.append(_arrays(pd.tH, pd.flowing, pd.n_roots, pd.result._value))
    pd = jc.phase_diagram(jnp.asarray(H[:8]), jnp.asarray(th[:8]), FITTED[2], lanes=4,
                          second_look=False)  # fmt: skip
    out.append(_arrays(pd.tH, pd.flowing, pd.n_roots, pd.result._value))
    return out


def _time_per_point():
    rng = np.random.default_rng(3)
    H = jnp.asarray(np.exp(rng.uniform(np.log(2), np.log(40), 64)))
    th = jnp.asarray(rng.uniform(19.5, 32, 64))

    def batch(i):
        return jc.phase_diagram(H, th + 1e-9 * i, second_look=False).tH

    jax.block_until_ready(batch(0))
    times = []
    for i in range(1, 6):
        t = time.perf_counter()
        jax.block_until_ready(batch(i))
        times.append(time.perf_counter() - t)
    return sorted(times)[2] / 64


def _compare(old, new):
    a, b = (json.load(open(f)) for f in (old, new))
    for part in ("states", "phase_diagrams"):
        for i, (x, y) in enumerate(zip(a[part], b[part])):
            for u, v in zip(x, y):
                u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
                if not np.array_equal(u, v, equal_nan=True):
                    rel = np.nanmax(np.abs(v - u) / np.maximum(np.abs(u), 1e-300))
                    print(f"{part}[{i}] differs: largest relative difference {rel:.2g}")
        print(f"{part}: {len(a[part])} rows compared")


def main():
    if sys.argv[1] == "--compare":
        return _compare(sys.argv[2], sys.argv[3])
    out = {"states": _states(), "phase_diagrams": _phase_diagrams()}
    if "--time" in sys.argv:
        out["phase_diagram_s_per_point"] = _time_per_point()
        print(f"phase_diagram, 64 thin points: {1e3 * out['phase_diagram_s_per_point']:.2f} ms")
    with open(sys.argv[1], "w") as fh:
        json.dump(out, fh)


if __name__ == "__main__":
    main()
