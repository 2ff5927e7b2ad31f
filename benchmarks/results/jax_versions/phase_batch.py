"""A mixed phase-diagram batch after compilation, and its answers, for comparing jax
versions (or the scan's integrator) side by side.

    cd benchmarks/results/jax_versions
    PYTHONPATH=CHECKOUT python phase_batch.py NAME.npz [--dopri8-scan]

72 points: 48 thin (H 2-40, theta 19.5-32 deg), 16 thick (H 40-80, theta 20.5-24 deg) and
8 within 1e-3 relative of H_stop on both sides at 21, 22, 24 and 27 deg (seeded), second
look off. The first call compiles; the median of the next three is printed per point. The
answers (tH, flowing, n_roots, result) go to NAME.npz; `--compare A.npz B.npz` prints how
far two runs' answers are apart. `--dopri8-scan` integrates the root scan with Dopri8
instead of the default Tsit5 (a probe: the scan's `Options` are patched). Not a test.
"""

import dataclasses
import sys
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)
import diffrax as dfx  # noqa: E402

import jaxchute as jc  # noqa: E402
from jaxchute import _shooting  # noqa: E402


def _points():
    rng = np.random.default_rng(1)
    H = np.concatenate([rng.uniform(2, 40, 48), rng.uniform(40, 80, 16)])
    th = np.concatenate([rng.uniform(19.5, 32, 48), rng.uniform(20.5, 24, 16)])
    for a in (21.0, 22.0, 24.0, 27.0):
        hs = float(jc.h_stop(a))
        H = np.append(H, [hs * (1 - 1e-3), hs * (1 + 1e-3)])
        th = np.append(th, [a, a])
    return H, th


def run(out, dopri8_scan):
    if dopri8_scan:
        scan_options = _shooting._scan_options
        _shooting._scan_options = lambda o: dataclasses.replace(
            scan_options(o), solver=dfx.Dopri8()
        )
    H, th = _points()
    first = jc.phase_diagram(H, th, second_look=False)
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(jc.phase_diagram(H, th, second_look=False).tH)
        ts.append(time.perf_counter() - t0)
    np.savez(
        out,
        tH=np.asarray(first.tH),
        flowing=np.asarray(first.flowing),
        n_roots=np.asarray(first.n_roots),
        result=np.asarray(first.result._value),
    )
    print(
        f"jax {jax.__version__}{' (Dopri8 scan)' if dopri8_scan else ''}: "
        f"{1e3 * np.median(ts) / len(H):.2f} ms a point (median of 3, {len(H)} points; "
        f"batches {', '.join(f'{t:.2f}' for t in ts)} s)"
    )


def compare(a, b):
    a, b = np.load(a), np.load(b)
    same = {k: bool(np.array_equal(a[k], b[k])) for k in ("flowing", "n_roots", "result")}
    rel = np.nanmax(np.abs(a["tH"] - b["tH"]) / np.abs(a["tH"]))
    print(f"{same}; tH at most {rel:.1e} apart (relative); {int(a['flowing'].sum())} flowing")


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        run(sys.argv[1], "--dopri8-scan" in sys.argv[2:])
