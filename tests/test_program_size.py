"""Each kernel is compiled once per program: the searches call their heaviest parts from
one place.

XLA inlines every call before compiling, so a function called from two places in a program
is compiled twice, and a diffrax solve with the loops around it is the largest part of any
program. On 2026-12-24 the threshold programs held 11 to 13 inlined solves (the sweep's
test, the continuation's Newton and the root scan's batch of shots each had two call
sites) and compiled in 18-27 s; with one call site each, 6 solves and 9-15 s; with the
hump-top bisections' regula falsi and the root's Newton in one loop on shots
(`_shooting.iterate`), 5 (docs/benchmarks.md, "One call site per kernel"); the census
and a phase-diagram chunk 4 -> 3 the same way (2026-12-25: the hump tops and Newton). These tests
lower the programs (no compilation) and count the copies (`_programs.inlined_copies`), so
that a change which adds a second call site fails here, not a week later in a latency
rerun. The bound is
the count of distinct integrations each program needs: one copy of each.
"""

import jax
import jax.numpy as jnp
import pytest

import jaxchute as jc
from jaxchute import _programs, _scan, _states, _threshold

OPTIONS = jc.Options()


def _copies(fn, *args):
    text = jax.jit(fn).trace(*args).lower().as_text()
    return _programs.inlined_copies(text)


def test_inlined_copies_counts_every_call_path():
    # main calls f twice and g once; f calls g: g is compiled three times, f twice
    text = "\n".join(
        [
            "func.func public @main() { call @f() call @f() call @g() }",
            "func.func private @f() { call @g() }",
            "func.func private @g() { }",
        ]
    )
    assert _programs.inlined_copies(text, prefix="") == {"main": 1, "f": 2, "g": 3}


@pytest.mark.parametrize(
    "name, fn, args, distinct",
    [
        # the census of a thin layer (flowing_states, solve's first program): the root
        # scan, the order-1 shot (the hump tops, then Newton on every bracket), the roots'
        # stability profiles; 4 before the hump tops and Newton shared a call (2026-12-25)
        (
            "census",
            lambda H, t, p: _states._census(H, t, p, jnp.asarray(80.0), OPTIONS, 8, False),
            (jnp.asarray(40.0), jnp.asarray(22.5), jc.Params()),
            3,
        ),
        # a phase-diagram chunk (4 thin points, lanes sequential): the same three
        (
            "phase_chunk",
            lambda h, t, r, p: _scan._chunk_of(h, t, r, p, OPTIONS, 8, False, 1),
            (jnp.full(4, 20.0), jnp.full(4, 22.0), jnp.full(4, True), jc.Params()),
            3,
        ),
        # the search in H: root scan, the order-1 shot (Newton on a root, the hump tops),
        # the root's stability profile, the fold Newton, the fold error at other tolerances
        (
            "h_stop",
            lambda t, p: _threshold._h_stop(t, p, OPTIONS, "single"),
            (jnp.array(22.0), jc.Params()),
            5,
        ),
        # the curve: the same search, the continuation's Newton being the search's own
        # (slow until 2026-12-25; 4-9 s of tracing, in CI's budget since the programs'
        # compilation fell by a third)
        (
            "hstop_curve",
            lambda th, p: _threshold._hstop_curve(th, p, OPTIONS),
            (jnp.array([22.0, 23.0]), jc.Params()),
            5,
        ),
    ],
)
def test_each_solve_is_inlined_once_per_call_site_needed(name, fn, args, distinct):
    copies = _copies(fn, *args)
    assert len(copies) == distinct, (name, copies)  # the distinct integrations
    assert sum(copies.values()) == distinct, (name, copies)  # each compiled once
