"""Why the root scan integrates at `Options.scan_rtol` = 1e-8 and not looser: the first
look's time per point and its verdicts at scan_rtol 1e-8, 1e-7 and 1e-6 (scan_atol 1e-2
of it), alternated in one run, then the states of layers just thicker than H_stop
(1e-6 ... 1e-3 relative) at each tolerance against those at 1e-8.

    cd benchmarks && python scan_tolerance.py OUT.json

Batches: 32 random thin points (H 2-40, theta 19.5-32 deg) and bench.py's mixed points
(thin, thick, near the threshold), at the paper's parameters, second look off. The states
past the fold: H_stop(theta) (1 + rel) at five angles, at the paper's parameters and the
fits of both experimental laws (phase_verdicts.SETS), where H_stop <= 80.
Not a test: it measures what a looser scan would cost in answers.
"""

import json
import sys
import time

import numpy as np
from bench import MIXED_KINDS, _mixed_points
from phase_verdicts import SETS

TOLERANCES = (1e-8, 1e-7, 1e-6)


def _options(jc, rtol):
    return jc.Options(scan_rtol=rtol, scan_atol=rtol * 1e-2)


def _first_look(jc, n_rep=2):
    """Median time per point and whether verdicts and root counts equal those at 1e-8."""
    H, th, kind = _mixed_points(jc, 0, quick=False)
    rng = np.random.default_rng(0)
    batches = {"random thin": (rng.uniform(2, 40, 32), rng.uniform(19.5, 32, 32))}
    batches.update({k: (H[kind == k], th[kind == k]) for k in MIXED_KINDS})
    times, same = {}, {}
    for rep in range(n_rep + 1):  # the first pass compiles
        for name, (h, t) in batches.items():
            runs = {}
            for rtol in TOLERANCES:
                t0 = time.perf_counter()
                pd = jc.phase_diagram(h, t, chunk_size=len(h), second_look=False,
                                      options=_options(jc, rtol))  # fmt: skip
                pd.flowing.block_until_ready()
                if rep:
                    times.setdefault(f"{name}_{rtol:g}", []).append(
                        (time.perf_counter() - t0) / len(h) * 1e3
                    )
                runs[rtol] = pd
            base = runs[TOLERANCES[0]]
            for rtol, pd in runs.items():
                same[f"{name}_{rtol:g}"] = bool(
                    np.array_equal(np.asarray(pd.flowing), np.asarray(base.flowing))
                    and np.array_equal(np.asarray(pd.n_roots), np.asarray(base.n_roots))
                )
    out = {k: {"ms_per_point": float(np.median(v)), "verdicts_as_at_1e-8": same[k]}
           for k, v in times.items()}  # fmt: skip
    for k, v in out.items():
        print(f"first look, {k}: {v['ms_per_point']:.1f} ms per point, verdicts and counts "
              f"as at 1e-8: {v['verdicts_as_at_1e-8']}", flush=True)  # fmt: skip
    return out


def _past_the_fold(jc):
    """Points where a looser scan's states differ from those at 1e-8 (count, tH, status)."""
    differ = {f"{r:g}": [] for r in TOLERANCES[1:]}
    n = 0
    for name, values in SETS.items():
        p = jc.Params(**values)
        for th in (20.5, 21.5, 22.0, 23.0, 25.0):
            hs = float(jc.h_stop(th, p, throw=False))
            if not np.isfinite(hs) or hs > 80:
                continue
            for rel in (1e-6, 1e-5, 1e-4, 1e-3):
                n += 1
                H = hs * (1 + rel)
                base = jc.flowing_states(H, th, p, throw=False, options=_options(jc, 1e-8))
                for rtol in TOLERANCES[1:]:
                    s = jc.flowing_states(H, th, p, throw=False, options=_options(jc, rtol))
                    k, kb = int(s.n_roots), int(base.n_roots)
                    equal = (
                        k == kb
                        and s.result == base.result
                        and np.allclose(np.asarray(s.tH)[:k], np.asarray(base.tH)[:kb], rtol=1e-9)
                    )
                    if not equal:
                        differ[f"{rtol:g}"].append(
                            {
                                "set": name,
                                "theta": th,
                                "rel": rel,
                                "n_roots": k,
                                "n_roots_at_1e-8": kb,
                                "result": str(s.result),
                            }  # fmt: skip
                        )
    for rtol, d in differ.items():
        print(f"past the fold, scan_rtol {rtol}: {len(d)} of {n} points differ", flush=True)
        for row in d:
            print("   ", row, flush=True)
    return {"points": n, "differ": differ}


def main(out_path):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxchute as jc

    out = {"first_look": _first_look(jc), "past_the_fold": _past_the_fold(jc)}
    with open(out_path, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1])
