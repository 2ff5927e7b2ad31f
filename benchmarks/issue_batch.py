"""The latency issue's batch: `phase_diagram` on 256 random points (H 20-80, theta 21-26
deg, seed 0), per point after compilation (best of 3), and 20 single `flowing_states`
under one jit; saves the stable states' tH to compare two checkouts.

    PYTHONPATH=/path/to/checkout python benchmarks/issue_batch.py OUT.npy

Run it at two checkouts one after the other (a `git worktree` each, from outside any
checkout) and compare the saved tH (`numpy.load`). Not a test: nothing here asserts a time.
"""

import sys
import time

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

import jaxchute as jc  # noqa: E402

print(jc.__file__)
rng = np.random.default_rng(0)
H = rng.uniform(20, 80, 256)
th = rng.uniform(21, 26, 256)
pd = jc.phase_diagram(H, th)
jax.block_until_ready(pd.flowing)
best = np.inf
for _ in range(3):
    t = time.perf_counter()
    pd = jc.phase_diagram(H, th)
    jax.block_until_ready(pd.flowing)
    best = min(best, time.perf_counter() - t)
print(
    f"phase_diagram 256: {1e3 * best / 256:.2f} ms/point, flowing {int(np.sum(pd.flowing))}, "
    f"n_roots summed {int(np.sum(pd.n_roots))}"
)
f = jax.jit(lambda h, t: jc.flowing_states(h, t, throw=False))
Hs = rng.uniform(5, 60, 20)
ths = rng.uniform(21, 30, 20)
jax.block_until_ready(f(Hs[0], ths[0]).tH)
t = time.perf_counter()
n = 0
for h, a in zip(Hs, ths):
    s = f(h, a)
    jax.block_until_ready(s.tH)
    n += int(s.n_roots)
print(f"flowing_states: {1e3 * (time.perf_counter() - t) / 20:.2f} ms/point, roots {n}")
np.save(sys.argv[1], np.asarray(pd.tH))
