import sys, time, json
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
import jaxchute as jc
jc.enable_compilation_cache(sys.argv[1])
rng = np.random.default_rng(0)
H = rng.uniform(20, 80, 32); th = rng.uniform(21, 26, 32)
calls = {
  "solve(40,22.5)": lambda: jc.solve(40.0, 22.5).tH,
  "solve(300,22)": lambda: jc.solve(300.0, 22.0).tH,
  "h_stop(22)": lambda: jc.h_stop(22.0),
  "theta_stop(300)": lambda: jc.theta_stop(300.0),
  "phase_diagram 32 pts": lambda: jc.phase_diagram(H, th, grid=False).flowing if 'grid' in jc.phase_diagram.__code__.co_varnames else jc.phase_diagram(H[:, None], th).flowing,
}
out = {}
for name, f in calls.items():
    jax.block_until_ready(f())
    ts = []
    for _ in range(5):
        t = time.perf_counter(); jax.block_until_ready(f()); ts.append(time.perf_counter() - t)
    out[name] = round(float(np.median(ts)) * 1e3, 1)
print(json.dumps(out))
