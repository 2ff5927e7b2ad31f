"""Importing jaxchute starts JAX's CPU backend with one intra-op thread (`_runtime`), and
gives every thread it started all the cores back; `JAXCHUTE_ONE_RUNTIME_THREAD=0` leaves
XLA's default pool. Each case in a fresh process on every core (the test workers are pinned
to one core each, and XLA sizes its pool to the cores a process may use)."""

import json
import os
import subprocess
import sys

import pytest

from jaxchute import _runtime

_THREADS = """
import json, os
try:  # every core, before jax starts a thread
    os.sched_setaffinity(0, range(os.cpu_count() or 1))
except OSError:  # a machine that lends this process fewer cores: those it has
    pass
import jaxchute
threads = {}
for t in os.listdir("/proc/self/task"):
    name = open(f"/proc/self/task/{t}/comm").read().strip()
    threads.setdefault(name, []).append(sorted(os.sched_getaffinity(int(t))))
print(json.dumps({"cores": sorted(os.sched_getaffinity(0)), "threads": threads}))
"""


def _threads_after_import(**env):
    out = subprocess.run(
        [sys.executable, "-c", _THREADS],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux")
def test_import_starts_one_intra_op_thread_and_leaves_every_core():
    default = _threads_after_import(JAXCHUTE_ONE_RUNTIME_THREAD="0")
    one = _threads_after_import()
    if len(default["cores"]) < 2 or "tf_XLAEigen" not in default["threads"]:
        pytest.skip("one core, or a jaxlib that names its intra-op threads otherwise")
    # XLA's pool: a thread per core
    assert len(default["threads"]["tf_XLAEigen"]) == len(default["cores"])
    assert len(one["threads"]["tf_XLAEigen"]) == 1
    # no thread of the process is left narrowed to the core the backend started on
    assert all(c == one["cores"] for group in one["threads"].values() for c in group)


def test_a_started_backend_is_left_alone():
    before = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    assert _runtime.start_backend() is False  # this process's backend runs already
    if before is not None:
        assert os.sched_getaffinity(0) == before
