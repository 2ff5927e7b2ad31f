"""Every field of `phase_diagram` (second look off: the scan's own verdicts) on 128 random
points (seed 7: 120 with H 2-80, 8 thick ones with H 80-300, theta 19.5-32 deg) at the
paper's parameters and at the fits of pouliquen_forterre_2002 and forterre_pouliquen_2003,
saved to compare two checkouts; then compared.

    PYTHONPATH=/path/to/checkout python benchmarks/phase_verdicts.py OUT.npz
    python benchmarks/phase_verdicts.py --compare OLD.npz NEW.npz

Run the first at two checkouts (a `git worktree` each). The comparison prints, per
parameter set and field, whether the two agree (tH: the largest relative difference).
Not a test: it checks a change against the code before it, not against an oracle.
"""

import sys

import numpy as np

SETS = {
    "paper": {},
    "pouliquen": dict(a=3.075, b=0.3443, beta=2.565, alpha0=0.05, z0=0.116),
    "forterre": dict(a=4.704, b=0.5872, beta=2.488, alpha0=0.05, z0=0.1068),
}


def points():
    rng = np.random.default_rng(7)
    H = np.concatenate([rng.uniform(2, 80, 120), rng.uniform(80, 300, 8)])
    return H, rng.uniform(19.5, 32, 128)


def run(out_path):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxchute as jc

    print(jc.__file__)
    H, th = points()
    out = {}
    for name, values in SETS.items():
        pd = jc.phase_diagram(H, th, jc.Params(**values), second_look=False)
        out[name + "_flowing"] = np.asarray(pd.flowing)
        out[name + "_tH"] = np.asarray(pd.tH)
        out[name + "_n_roots"] = np.asarray(pd.n_roots)
        out[name + "_result"] = np.asarray(pd.result._value)
        out[name + "_every_root_sought"] = np.asarray(pd.every_root_sought)
    np.savez(out_path, **out)


def compare(old_path, new_path):
    old, new = np.load(old_path), np.load(new_path)
    for key in old.files:
        a, b = old[key], new[key]
        if key.endswith("_tH"):
            same_nan = np.array_equal(np.isnan(a), np.isnan(b))
            m = np.isfinite(a) & np.isfinite(b)
            worst = float(np.max(np.abs(a[m] - b[m]) / np.abs(a[m]))) if m.any() else 0.0
            print(
                f"{key:32s} NaN where jammed: {'same' if same_nan else 'DIFFER'}; "
                f"largest relative difference {worst:.1e}"
            )
        else:
            print(f"{key:32s} {'equal' if np.array_equal(a, b) else 'DIFFER'}")


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        run(sys.argv[1])
