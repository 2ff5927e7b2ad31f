"""JAX's CPU backend started with one intra-op thread, when jaxchute is imported.

Why. This solver's programs are loops of small steps (an adaptive Runge-Kutta step of a
few variables, a Newton iteration of a few unknowns). XLA's CPU runtime splits the larger
operations of such a loop between the threads of its intra-op pool, and each hand-off
between threads costs more than the work handed over. Measured on a 2-core CPU after
compilation, fresh processes alternated (`python benchmarks/pinned.py`, three runs on
2026-12-23, docs/benchmarks.md): most calls 1.4-1.9 times faster best to best (`h_stop(22)`
39-44 ms against 54-66 ms with XLA's pool, a phase-diagram point 26-27 against 36-41 ms,
`solve(400, 22)` 224-255 against 382-438 ms); the answers the same to the last bit for thin
layers and within 2e-16 (rounding) for multiple shooting.

How. JAX has no option for the pool's size: XLA sizes it, when the CPU backend starts, to
the cores the process may run on. Importing jaxchute starts the backend anyway (its
default `Params()` are arrays), so it starts it with the process narrowed to one core, and
then gives every thread started meanwhile all the cores back: compilation and the other
threads keep every core. Nothing changes where the backend had started before the import,
or with `JAXCHUTE_ONE_RUNTIME_THREAD=0` (for a process whose other JAX work wants XLA's
threads), or where the platform cannot set CPU affinities.
"""

import os

import jax

ENV = "JAXCHUTE_ONE_RUNTIME_THREAD"


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # pragma: no cover - another jax
        return True  # cannot tell: leave the backend alone


def _threads() -> set[int]:
    return {int(t) for t in os.listdir("/proc/self/task")}


def start_backend() -> bool:
    """Start JAX's backends with one intra-op thread (see the module's docstring); returns
    whether it did."""
    if os.environ.get(ENV, "1") == "0" or _backend_started():
        return False
    if not hasattr(os, "sched_setaffinity") or not os.path.isdir("/proc/self/task"):
        return False  # pragma: no cover - not Linux
    cores = os.sched_getaffinity(0)
    before = _threads()
    os.sched_setaffinity(0, {min(cores)})
    try:
        jax.devices()  # starts the backends and their thread pools
    finally:
        os.sched_setaffinity(0, cores)
        for tid in _threads() - before:
            try:
                os.sched_setaffinity(tid, cores)
            except OSError:  # pragma: no cover - a thread that has ended since
                pass
    return True


start_backend()  # on import, before any other module of jaxchute makes an array
