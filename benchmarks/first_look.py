"""How often the scan's own verdict (`phase_diagram(second_look=False)`, "the first look")
misses a stable state that the second look then finds, with the top of the root range
refined (`Options.refine_top_levels`, default) and without (`refine_top_levels=0`, the
scan before it), measured side by side in one run; and how many of 120 random thin points
(`phase_verdicts.points`) pay a further level at all; then the first look's time per point
at the paper's parameters, before and after, alternated in one run.

    python benchmarks/first_look.py OUT.json

Rows of 74 angles, theta_inf + 0.05 ... + 7.35 deg in steps of 0.1, at H = 40 and 80, at
the paper's parameters and at the fits of pouliquen_forterre_2002 and
forterre_pouliquen_2003. The reference verdict is the default `phase_diagram` (with the
second look). A first-look miss costs a second look (0.3-1 s a point).
Not a test: the oracle checks of the states found are in tests/test_second_look.py.
"""

import json
import sys

import numpy as np
from phase_verdicts import SETS, points

ROW_H = (40.0, 80.0)


def main(out_path):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import jaxchute as jc
    from jaxchute._shooting import _top_suspicious, scan_residual

    variants = {"before": jc.Options(refine_top_levels=0), "after": jc.Options()}
    out = {}
    for name, values in SETS.items():
        params = jc.Params(**values)
        theta = np.round(np.arange(0.05, 7.4, 0.1) + float(jc.theta_inf(params)), 3)
        for H in ROW_H:
            Hs = np.full(theta.shape, H)
            reference = np.asarray(jc.phase_diagram(Hs, theta, params).flowing)
            row = {"flowing": int(reference.sum())}
            for tag, options in variants.items():
                pd = jc.phase_diagram(Hs, theta, params, second_look=False, options=options)
                first = np.asarray(pd.flowing)
                row[f"missed_{tag}"] = int(np.sum(reference & ~first))
                row[f"extra_{tag}"] = int(np.sum(first & ~reference))
            out[f"{name}_H{H:g}"] = row
            print(f"{name}, H = {H:g}, {len(theta)} angles ({row['flowing']} flowing): the "
                  f"first look misses {row['missed_before']} before, {row['missed_after']} "
                  f"after (flowing where the reference is not: {row['extra_before']}, "
                  f"{row['extra_after']})", flush=True)  # fmt: skip
    H, th = points()
    o = variants["before"]

    def pays(h, t, p):
        return _top_suspicious(scan_residual(h, jnp.deg2rad(t), p, o), o.refine_intervals)

    pays_batch = jax.jit(jax.vmap(pays, in_axes=(0, 0, None)))
    for name, values in SETS.items():
        n = int(np.sum(np.asarray(pays_batch(H[:120], th[:120], jc.Params(**values)))))
        out[f"{name}_random_thin_paying_a_top_level"] = n
        print(f"{name}: {n} of 120 random thin points pay a further level", flush=True)
    out["per_point_ms"] = _per_point_times(jc, variants)
    with open(out_path, "w") as f:
        json.dump(out, f, indent=1)


def _per_point_times(jc, variants, n_rep=4):
    """The first look's time per point at the paper's parameters, before and after,
    alternated in one run (median of `n_rep`): bench.py's mixed points, kind by kind."""
    import time

    from bench import MIXED_KINDS, _mixed_points

    H, th, kind = _mixed_points(jc, 0, quick=False)
    times = {f"{k}_{v}": [] for k in MIXED_KINDS for v in variants}
    for rep in range(n_rep + 1):  # the first pass compiles
        for name in MIXED_KINDS:
            sel = kind == name
            for tag, options in variants.items():
                t0 = time.perf_counter()
                pd = jc.phase_diagram(H[sel], th[sel], chunk_size=int(sel.sum()),
                                      second_look=False, options=options)  # fmt: skip
                pd.flowing.block_until_ready()
                if rep:
                    times[f"{name}_{tag}"].append((time.perf_counter() - t0) / sel.sum() * 1e3)
    out = {key: float(np.median(v)) for key, v in times.items()}
    for name in MIXED_KINDS:
        before, after = out[f"{name}_before"], out[f"{name}_after"]
        n = int(np.sum(kind == name))
        print(f"first look per point, paper's parameters, {name} ({n} points): "
              f"{before:.1f} ms before, {after:.1f} ms after", flush=True)  # fmt: skip
    return out


if __name__ == "__main__":
    main(sys.argv[1])
