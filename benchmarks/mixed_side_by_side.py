"""The mixed batch of `bench.py` timed with the jaxchute of one checkout: per-point time of
the batched solve, with and without the second look, and every point's tH (to compare
versions of the code side by side, in one session, on one machine).

    git worktree add /tmp/old <commit>
    PYTHONPATH=/tmp/old python benchmarks/mixed_side_by_side.py CACHE OUT.json [--per-kind]

Each run uses the checkout that `import jaxchute` finds (PYTHONPATH first), its own
compilation cache CACHE (compiled once, then timed twice: the minimum is reported) and the
80 points of `bench._mixed_points` (made with the checkout's own theta_stop; pass
`--points FILE.npy` to reuse one set across checkouts). `--per-kind` also times each kind
of point alone (`bench._mixed_per_kind`; needs a checkout whose bench.py has it).
Writes OUT.json: the jaxchute file used, the times, and the tH of every point.
"""

import argparse
import json
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).parent))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cache")
    ap.add_argument("out")
    ap.add_argument("--points", help="a (2, n) .npy of H and theta_deg to reuse")
    ap.add_argument("--per-kind", action="store_true")
    a = ap.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    import bench

    import jaxchute as jc

    jc.enable_compilation_cache(a.cache)
    if a.points:
        H, th = np.load(a.points)
    else:
        H, th, _ = bench._mixed_points(
            jc, bench._n_scipy_points("phase_diagram_mixed", False), False
        )
    res = {"file": jc.__file__, "points": len(H)}
    for look in (False, True):

        def f(look=look):
            return jc.phase_diagram(H, th, chunk_size=len(H), second_look=look)

        np.asarray(f().tH)  # compile
        ts = []
        for _ in range(2):
            t = time.perf_counter()
            v = np.asarray(f().tH)
            ts.append(time.perf_counter() - t)
        res[f"second_look={look}"] = min(ts) / len(H)
        res[f"tH look={look}"] = v.tolist()
    if a.per_kind:
        res["per_kind"] = bench._mixed_per_kind(jc, False, 2)
    pathlib.Path(a.out).write_text(json.dumps(res, indent=1))
    print({k: v for k, v in res.items() if k.startswith("second_look")})


if __name__ == "__main__":
    main()
