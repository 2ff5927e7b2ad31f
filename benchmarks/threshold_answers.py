"""Every field of `h_stop` and `theta_stop` (full output) at 52 inputs, and of `hstop_curve`
and `_folds.fold_curve` (both modes, with and without continuation) at 9 parameter sets,
saved to compare two checkouts; then compared.

    PYTHONPATH=/path/to/checkout python benchmarks/threshold_answers.py OUT.npz
    python benchmarks/threshold_answers.py --compare OLD.npz NEW.npz

Inputs: h_stop at 11 angles and theta_stop at 5 thicknesses at the paper's parameters, 3
of each at the two fits of fits/README, and one of each at 12 random draws of the region
fits explore (seed 0); curves from theta_inf - 0.3 to theta_inf + 15 deg (8 angles) and
fold curves in theta at H = 2 ... 30 at the paper's parameters, the two fits and 6 draws
(seed 1). Run the first at two checkouts (a `git worktree` each). Not a test: it checks a
change against the code before it, not against an oracle.
"""

import sys

import numpy as np

FITS = [
    dict(a=4.704, b=0.5872, beta=2.488, alpha0=0.05, z0=0.1068),
    dict(a=3.075, b=0.3443, beta=2.565, alpha0=0.05, z0=0.116),
]


def _draw(jc, rng):
    def lu(lo, hi):
        return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))

    return jc.Params(
        a=lu(0.3, 10), b=lu(0.02, 1), beta=float(rng.uniform(1.1, 4)), alpha0=lu(0.005, 0.3),
        z0=lu(0.05, 2),
    )  # fmt: skip


def _flat(jax, tree):
    return np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in jax.tree.leaves(tree)])


def _thresholds(jax, jc, out):
    rng = np.random.default_rng(0)
    cases = [
        ("h", th, jc.Params()) for th in (19.5, 20.05, 20.1, 20.5, 21, 22, 23, 25, 30, 40, 60)
    ]
    cases += [("t", H, jc.Params()) for H in (2.0, 5.0, 10.0, 20.0, 40.0)]
    for fit in FITS:
        cases += [("h", th, jc.Params(**fit)) for th in (22.0, 25.0, 30.0)]
        cases += [("t", H, jc.Params(**fit)) for H in (3.0, 10.0, 30.0)]
    for _ in range(12):
        p = _draw(jc, rng)
        cases.append(("t", float(np.exp(rng.uniform(np.log(2), np.log(40)))), p))
        cases.append(("h", float(jc.theta_inf(p)) + float(rng.uniform(0.5, 15)), p))
    for j, (kind, v, p) in enumerate(cases):
        f = jc.h_stop if kind == "h" else jc.theta_stop
        out[f"{j}_{kind}_{v:.4f}"] = _flat(jax, f(v, p, full_output=True, throw=False))


def _curves(jax, jc, out):
    import jax.numpy as jnp

    from jaxchute import _folds

    rng = np.random.default_rng(1)
    sets = [jc.Params()] + [jc.Params(**f) for f in FITS] + [_draw(jc, rng) for _ in range(6)]
    o = jc.Options()
    in_H = jax.jit(lambda f, p, b: _folds.fold_curve(f, p, o, "H", b))
    in_theta = jax.jit(lambda f, p, b: _folds.fold_curve(f, p, o, "theta", b))
    for i, p in enumerate(sets):
        ti = float(jc.theta_inf(p))
        th = np.sort(np.concatenate([[ti - 0.3], ti + np.array([0.2, 0.5, 1, 2, 4, 8, 15])]))
        out[f"{i}_curve"] = _flat(jax, jc.hstop_curve(list(th), p, full_output=True, throw=False))
        for b in (False, True):
            out[f"{i}_fcH_{b}"] = _flat(jax, in_H(jnp.deg2rad(jnp.asarray(th)), p, b))
            H = jnp.asarray([2.0, 4.0, 8.0, 15.0, 30.0])
            out[f"{i}_fcT_{b}"] = _flat(jax, in_theta(H, p, b))


def compare(old_path, new_path):
    old, new = np.load(old_path), np.load(new_path)
    differ = 0
    for k in old.files:
        a, b = old[k], new[k]
        if not np.array_equal(a, b, equal_nan=True):
            differ += 1
            rel = np.nanmax(np.abs(a - b) / np.maximum(np.abs(a), 1e-300))
            print(f"{k}: differs, largest relative difference {rel:.1e}")
    print(f"{len(old.files)} answers, {len(old.files) - differ} bitwise equal, {differ} differ")


def main(collectors=(_thresholds, _curves)):
    """`--compare OLD NEW`, or the answers of each `collector(jax, jc, out)` saved."""
    if sys.argv[1] == "--compare":
        return compare(sys.argv[2], sys.argv[3])
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxchute as jc

    out = {}
    for collect in collectors:
        collect(jax, jc, out)
    np.savez(sys.argv[1], **out)
    print(f"{len(out)} answers written to {sys.argv[1]}")


if __name__ == "__main__":
    main()
