"""Every public entry point called once with concrete arguments: the programs that a fresh
process must find in the persistent cache (`test_compilation_cache`)."""

import jax

import jaxchute as jc

CALLS = {
    "solve": lambda: jc.solve(40.0, 22.5).tH,
    "flowing_states": lambda: jc.flowing_states(40.0, 22.5).tH,
    "h_stop": lambda: jc.h_stop(22.0),
    "grad h_stop": lambda: jax.grad(jc.h_stop)(22.0),
    "theta_stop": lambda: jc.theta_stop(20.0),
    "theta_inf": lambda: jc.theta_inf(jc.Params(a=2.0)),
    "hstop_curve": lambda: jc.hstop_curve([30.0, 22.0, 21.0, 19.0]),
    # a grid of 4 points: one chunk of 4, the program of test_scan
    "phase_diagram": lambda: jc.phase_diagram([[5.0], [40.0]], [21.0, 22.5]).flowing,
    # the walk to H = 40 (its start: theta_stop's program)
    "threshold_curve": lambda: jc.threshold_curve(jc.Params(), H=(2.0, 40.0)).H,
}
