"""Every field of `phase_diagram` (second look off: the scan's own verdicts) on 128 random
points (seed 7: 120 with H 2-80, 8 thick ones with H 80-300, theta 19.5-32 deg) and on 40
thick layers near their threshold (H = 100 ... 1000, theta = theta_stop(H) - 0.2 ... + 6
deg: keys `*_thick_*`, with the angles and the multiple-shooting Newton iterations the
batch took) at the paper's parameters and at the fits of pouliquen_forterre_2002 and
forterre_pouliquen_2003, saved to compare two checkouts; then compared.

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


THICK_H = (100.0, 160.0, 250.0, 400.0, 1000.0)
THICK_OFFSETS_DEG = (-0.2, -0.02, -0.002, 0.002, 0.02, 0.2, 2.0, 6.0)


def run(out_path):
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxchute as jc
    from jaxchute import _multiple_shooting, _newton

    iterations = []

    def counted(*args, **kwargs):  # multiple shooting's Newton solves, counted
        state = _newton.newton(*args, **kwargs)
        jax.debug.callback(lambda k: iterations.append(int(k)), state.k)
        return state

    _multiple_shooting.newton = counted
    print(jc.__file__)
    H, th = points()
    out = {}
    for name, values in SETS.items():
        params = jc.Params(**values)
        th_stop = [float(jc.theta_stop(h, params, throw=False)) for h in THICK_H]
        H_thick = np.repeat(THICK_H, len(THICK_OFFSETS_DEG))
        th_thick = (np.array(th_stop)[:, None] + np.array(THICK_OFFSETS_DEG)).ravel()
        out[name + "_thick_theta_deg"] = th_thick
        for key, (H_, th_) in {name: (H, th), name + "_thick": (H_thick, th_thick)}.items():
            iterations.clear()
            pd = jc.phase_diagram(H_, th_, params, second_look=False)
            out[key + "_flowing"] = np.asarray(pd.flowing)
            out[key + "_tH"] = np.asarray(pd.tH)
            out[key + "_n_roots"] = np.asarray(pd.n_roots)
            out[key + "_result"] = np.asarray(pd.result._value)
            out[key + "_every_root_sought"] = np.asarray(pd.every_root_sought)
            out[key + "_ms_iterations"] = np.asarray(sum(iterations))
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
        elif key.endswith("_ms_iterations"):
            print(f"{key:32s} {int(a)} -> {int(b)} (not compared)")
        else:
            print(f"{key:32s} {'equal' if np.array_equal(a, b) else 'DIFFER'}")


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        compare(sys.argv[2], sys.argv[3])
    else:
        run(sys.argv[1])
