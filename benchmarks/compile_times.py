"""Where the test suite's time goes: JAX's tracing, lowering and XLA compilation per test,
and per stored program (`jaxchute._programs`) by name and static configuration.

A pytest plugin and its report. Run the suite with it (a fresh cache, as CI does):

    PYTHONPATH=benchmarks JAXCHUTE_TEST_CACHE=$(mktemp -d) \\
        COMPILE_TIMES_OUT=benchmarks/results/test_compile_times pytest -p compile_times

Each xdist worker writes `<COMPILE_TIMES_OUT>/<worker>.json`: per test its wall time, the
summed durations of JAX's `jaxpr_trace`, `jaxpr_to_mlir_module` and `backend_compile`
events, the persistent-cache hits and misses, and each compilation as
(jitted function @ stored program: static configuration, seconds). Then

    python benchmarks/compile_times.py benchmarks/results/test_compile_times

prints the programs by total compilation time, with the tests that compiled them (a
program compiled by both workers at once appears twice), and the tests by time spent
outside JAX's compilation pipeline (the oracle, finite differences, the runs themselves).
Not a test: nothing here asserts a time.
"""

import collections
import json
import os
import pathlib
import sys
import time

_EVENTS = ("jaxpr_trace_duration", "jaxpr_to_mlir_module_duration", "backend_compile_duration")
_acc: collections.Counter = collections.Counter()
_compiles: list = []
_current = ["-"]
_rows: list = []


def _on_duration(event, secs, **kw):
    short = event.rsplit("/", 1)[-1]
    _acc[short] += secs
    if short == "backend_compile_duration":
        _compiles.append((f"{kw.get('fun_name', '?')}@{_current[0]}", round(secs, 2)))


def _on_event(event, **kw):
    _acc["n:" + event.rsplit("/", 1)[-1]] += 1


def pytest_configure(config):
    from jax._src import monitoring  # private: the only per-event hook JAX has

    monitoring.register_event_duration_secs_listener(_on_duration)
    monitoring.register_event_listener(_on_event)


def pytest_collection_finish(session):
    """Name each compilation by the stored program being run (after conftest's import)."""
    from jaxchute import _programs

    stored = _programs._stored

    def named(name, fn, args, static):
        previous, _current[0] = _current[0], f"{name}:{static!r}"[:120]
        try:
            return stored(name, fn, args, static)
        finally:
            _current[0] = previous

    _programs._stored = named


try:
    import pytest

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _acc.clear()
        _compiles.clear()
        t = time.perf_counter()
        yield
        row = dict(test=item.nodeid, wall=time.perf_counter() - t, compiles=list(_compiles))
        _rows.append({**row, **_acc})

except ImportError:  # the report alone needs no pytest
    pass


def pytest_sessionfinish(session):
    out = pathlib.Path(os.environ.get("COMPILE_TIMES_OUT", "compile_times"))
    out.mkdir(parents=True, exist_ok=True)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    if _rows:
        (out / f"{worker}.json").write_text(json.dumps(_rows))


def report(directory):
    rows = []
    for path in sorted(pathlib.Path(directory).glob("*.json")):
        rows += [dict(r, worker=path.stem) for r in json.loads(path.read_text())]
    totals = {k: sum(r.get(k, 0.0) for r in rows) for k in ("wall",) + _EVENTS}
    print("summed over workers (s):", {k: round(v) for k, v in totals.items()})
    programs = collections.defaultdict(list)
    for r in rows:
        for name, secs in r["compiles"]:
            if secs >= 0.5:
                programs[name].append((secs, r["worker"], r["test"].split("::")[-1][:45]))
    print("\nprograms by compilation time (s), the tests that compiled them:")
    for name, uses in sorted(programs.items(), key=lambda kv: -sum(u[0] for u in kv[1])):
        tests = ", ".join(f"{s:.0f} {w} {t}" for s, w, t in sorted(uses, reverse=True)[:3])
        print(f"{sum(u[0] for u in uses):6.1f}  {name[:90]}\n        {tests}")
    print("\ntests by time outside tracing, lowering and compilation (s):")
    for r in rows:
        r["rest"] = r["wall"] - sum(r.get(k, 0.0) for k in _EVENTS)
    for r in sorted(rows, key=lambda r: -r["rest"])[:25]:
        print(f"{r['rest']:6.1f} of {r['wall']:6.1f}  {r['test']}")


if __name__ == "__main__":
    report(sys.argv[1] if len(sys.argv) > 1 else "compile_times")
