"""Traced programs kept on disk, so that a fresh process neither compiles nor traces them.

JAX's persistent compilation cache (see `_cache`) stores compiled executables, but finds
them by the lowered program: every process still traces and lowers each entry point before
it can look it up, and for a solver built on diffrax that costs seconds. With the cache
switched on, a public entry point called with concrete arguments (not under the caller's
own `jit`, `vmap` or `grad`) is instead exported once with `jax.export`, serialised next to
the compiled programs, and later processes deserialise it and call it: no tracing, and a
cache hit for the compilation.

A stored program is found by a key of everything it depends on: the source of every
jaxchute module, the jax and jaxlib versions, the backend and device kind, float64, the
entry point's static configuration (its `Options`, sizes and flags) and the shapes, dtypes
and tree structure of its arguments. Any change gives a new key, so a stale program is never
used. Where a program cannot be exported (a custom call outside JAX's stable set, say) or
read back, the entry point is traced as usual.
"""

import collections
import concurrent.futures
import contextlib
import hashlib
import importlib.metadata
import os
import pathlib
import pickle
import re
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

_PACKAGE = pathlib.Path(__file__).parent
_state = {"dir": None, "source": None}
_loaded: dict = {}  # key -> (future of the compiled program, output tree, output avals)
_failed: set = set()


# On CPU, the XLA of jax 0.10 compiles this solver's loop-heavy programs about 30 % faster
# without its new fusion emitters, and runs them no slower (measured on h_stop: 9.1 s of
# compilation -> 6.2 s, 0.33 s -> 0.28 s per call). The XLA of jaxlib 0.11 and later has no
# such option. Decided by the jaxlib version, not by a probe compilation: a probe was one
# more compilation in every process, and on jax 0.12 not one the persistent cache stored.
_CPU_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
_options_state: dict = {}


def _jaxlib_version() -> tuple:
    try:
        return tuple(int(x) for x in importlib.metadata.version("jaxlib").split(".")[:2])
    except (importlib.metadata.PackageNotFoundError, ValueError):  # unknown: the newest
        return (1 << 30,)


def compiler_options() -> dict:
    """XLA compile options for jaxchute's stored programs on this backend."""
    if "value" not in _options_state:
        old_xla = _jaxlib_version() < (0, 11)
        cpu = jax.default_backend() == "cpu"
        _options_state["value"] = dict(_CPU_OPTIONS) if (cpu and old_xla) else {}
    return _options_state["value"]


def set_program_dir(path):
    """Where programs are kept (`None` switches the store off). The programs already
    loaded stay loaded when the directory does not change (loading one again costs about
    a second: deserialising, lowering and a persistent-cache read)."""
    new = None if path is None else pathlib.Path(path)
    if new != _state["dir"]:
        _loaded.clear()
    _state["dir"] = new


def _source_hash():
    if _state["source"] is None:
        h = hashlib.sha256()
        for f in sorted(_PACKAGE.glob("*.py")):
            h.update(f.name.encode())
            h.update(f.read_bytes())
        _state["source"] = h.hexdigest()
    return _state["source"]


def _dtype(x):
    """x's dtype without waiting for it: `np.asarray` of a jax array still being computed
    (a previous program's output) blocks until it is ready and copies it to the host."""
    return x.dtype if isinstance(x, (jax.Array, np.ndarray)) else np.asarray(x).dtype


def _key(name, static, treedef, leaves):
    import jaxlib

    device = jax.devices()[0]
    parts = [
        _source_hash(),
        jax.__version__,
        jaxlib.__version__,
        device.platform,
        getattr(device, "device_kind", ""),
        str(jax.config.read("jax_enable_x64")),
        name,
        repr(static),
        str(treedef),
        repr([(np.shape(x), str(_dtype(x))) for x in leaves]),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


def _concrete(leaves):
    return not any(isinstance(x, jax.core.Tracer) for x in leaves)


def _export(fn, static, treedef, leaves):
    out_tree = []

    def flat(*xs):
        out = fn(*jax.tree_util.tree_unflatten(treedef, xs), *static)
        out_leaves, tree = jax.tree_util.tree_flatten(out)
        out_tree.append(tree)
        return out_leaves

    specs = [jax.ShapeDtypeStruct(np.shape(x), _dtype(x)) for x in leaves]
    exported = jax.export.export(jax.jit(flat))(*specs)
    return exported, out_tree[0]


def _load(path):
    blob = pickle.loads(path.read_bytes())
    exported = jax.export.deserialize(bytearray(blob["program"]))
    return exported, jax.tree_util.tree_structure(pickle.loads(blob["template"]))


def run(name: str, fn, jitted, args: tuple, static: tuple):
    """`fn(*args, *static)`: through a stored program where the store is on and `args` are
    concrete, else by `jitted` (the same function, jitted) as usual. `static` is the
    hashable configuration (options, sizes, flags)."""
    out = _stored(name, fn, args, static)
    return jitted(*args, *static) if out is None else out


def _stored(name: str, fn, args: tuple, static: tuple):
    leaves, treedef = jax.tree_util.tree_flatten(args)
    entry = _prepared(name, fn, treedef, leaves, static)
    if entry is None:
        return None
    key, compiling, out_tree, _ = entry
    try:
        program = compiling.result()
        with _outside_transformations():
            return jax.tree_util.tree_unflatten(out_tree, program(*leaves))
    except Exception:  # noqa: BLE001 - a stored program that cannot run here: trace instead
        _failed.add(key)
        _loaded.pop(key, None)
        return None


def prefetch(name: str, fn, args: tuple, static: tuple):
    """Start compiling the stored program that `run(name, fn, ..., args, static)` will
    call, and return at once with the shapes of its output (`jax.ShapeDtypeStruct`s in
    its tree), or None where no stored program will serve it. Only the shapes and dtypes
    of `args` count: zeros of the right shapes will do. An entry point that knows which
    programs it needs next (a fit: its folds, its step and theta_c's chain) prefetches
    them all first, so that they compile side by side on the machine's cores while it
    runs the first (on a 2-core CPU h_stop's and theta_stop's programs compiled in
    9.2-10.3 s side by side against 15.6-16.2 s one after the other:
    `benchmarks/compile_side_by_side.py`)."""
    leaves, treedef = jax.tree_util.tree_flatten(args)
    entry = _prepared(name, fn, treedef, leaves, static)
    if entry is None:
        return None
    _, _, out_tree, out_avals = entry
    shapes = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in out_avals]
    return jax.tree_util.tree_unflatten(out_tree, shapes)


_COMPILERS: list = []  # the pool of threads that compile stored programs (made on first use)


def _compile_later(lowered):
    """A future of `lowered.compile()`, run by a thread of a pool as wide as the machine
    (at most 4): XLA's compilation releases the GIL, so that programs compile side by
    side while Python goes on (tracing the next program, or running one). Lowering stays
    in the caller's thread: JAX's tracing is not documented as thread-safe."""
    if not _COMPILERS:
        workers = max(1, min(4, os.cpu_count() or 1))
        _COMPILERS.append(
            concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix="jaxchute-xla")
        )
    return _COMPILERS[0].submit(lowered.compile)


def wait_for_compilations():
    """Block until every compilation started by `prefetch` has finished (one whose program
    was never called included: a process waits for them at exit anyway)."""
    while _COMPILERS:
        _COMPILERS.pop().shutdown(wait=True)


def _prepared(name: str, fn, treedef, leaves, static):
    """(key, future of the compiled program, output structure, output avals) of the stored
    program for these arguments: read from the store or exported into it, lowered, and its
    compilation started (`_compile_later`); None where no stored program serves it."""
    directory = _state["dir"]
    if directory is None or not _concrete(leaves) or len(jax.devices()) > 1:
        return None
    if " at 0x" in repr(static):  # an object named by its address: no stable key
        return None
    key = _key(name, static, treedef, leaves)
    if key in _failed:
        return None
    if key not in _loaded:
        path = directory / f"{name}-{key}.jaxexport"
        try:
            exported, out_tree = _read_or_export(path, fn, static, treedef, leaves)
            # Every argument placed on the one device: a jitted call lowers (and compiles)
            # once per placement of its arguments (and per weak type): the compiled
            # executable is called directly, for every placement and weak type alike.
            device = jax.sharding.make_single_device_sharding(jax.devices()[0])
            program = jax.jit(
                exported.call, in_shardings=device, compiler_options=compiler_options()
            )
            specs = [
                jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=device) for a in exported.in_avals
            ]
            compiling = _compile_later(program.lower(*specs))
        except Exception:  # noqa: BLE001 - not exportable or unreadable: trace as usual
            _failed.add(key)
            return None
        _loaded[key] = (compiling, out_tree, exported.out_avals)
    return (key, *_loaded[key])


def _read_or_export(path, fn, static, treedef, leaves):
    """The exported program kept at `path` and its output structure; exported and written
    there first where there is none."""
    if not path.exists():
        exported, out_tree = _export(fn, static, treedef, leaves)
        # the output structure travels as a pickled template (its treedef does not
        # round-trip through pickle for equinox modules)
        template = jax.tree_util.tree_unflatten(out_tree, [0] * out_tree.num_leaves)
        blob = pickle.dumps({"program": exported.serialize(), "template": pickle.dumps(template)})
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{np.random.randint(1 << 30)}")
        tmp.write_bytes(blob)
        tmp.replace(path)  # atomic: concurrent processes never read a partial file
    # call what later processes will load (an exported program and its deserialised copy
    # lower to different modules: two compilations)
    return _load(path)


@contextlib.contextmanager
def _outside_transformations():
    """A context in which a stored program runs as in a plain call. Inside the derivative
    rule of `run_differentiable`, under the user's `jax.grad`, JAX's linearisation is the
    current trace: a call of a jitted program there, even with concrete arguments, is split
    into known and unknown parts, and the known part is lowered and compiled as a new
    program (another module, another persistent-cache key: 9-12 s for h_stop's). Under
    JAX's evaluation trace it runs as it is, the program already compiled. JAX's name stack
    ("jvp(...)"), which enters the op names of the lowered module, is reset too. Both are
    private to JAX (it has no public way to leave a transformation); where they are gone,
    the program runs as before, compiled once more."""
    try:
        from jax._src import core, source_info_util

        contexts = (core.eval_context(), source_info_util.reset_name_stack())
    except (ImportError, AttributeError):
        contexts = ()
    with contextlib.ExitStack() as stack:
        for c in contexts:
            stack.enter_context(c)
        yield


def _inexact(x):
    return jnp.issubdtype(jnp.result_type(x), jnp.inexact)


def _with_jacobian(fn):
    """fn's output and the Jacobian of its inexact output leaves w.r.t. every leaf of its
    array arguments (forward mode: few inputs, as for a threshold and its parameters)."""

    def jac(args, *static):
        leaves, treedef = jax.tree_util.tree_flatten(args)

        def g(*xs):
            out = fn(*jax.tree_util.tree_unflatten(treedef, xs), *static)
            return [y for y in jax.tree_util.tree_leaves(out) if _inexact(y)], out

        J, value = jax.jacfwd(g, argnums=tuple(range(len(leaves))), has_aux=True)(*leaves)
        return value, J

    return jac


_JACOBIANS: dict = {}
_TANGENTS: dict = {}


class Output(NamedTuple):
    """A tangent rule's `point_like` (see `run_differentiable`) saying that the rule's
    point is the entry point's own output, traced or not; `like(args, static)` gives its
    shapes (`prefetch`'s, or None) without tracing the entry point."""

    like: Callable


def first_accepted(runner, args: tuple, statics: tuple, accept):
    """`runner(args, static)` with each static configuration of `statics` in turn until
    one's output passes `accept`: (output, the configuration that gave it; the last one
    otherwise)."""
    for static in statics[:-1]:
        out = runner(args, static)
        if accept(out):
            return out, static
    return runner(args, statics[-1]), statics[-1]


def _run_accepted(name: str, fn, jitted, args: tuple, statics: tuple, accept):
    """`first_accepted` by `run` of one entry point's programs."""

    def runner(args_, static):
        return run(name, fn, jitted, args_, static)

    return first_accepted(runner, args, statics, accept)


def run_first(name: str, fn, jitted, args: tuple, statics: tuple, accept):
    """`run` with each static configuration of `statics` in turn until one's output
    passes `accept` (concrete values), the last one's output otherwise: a thin layer's
    small program first, the one that also follows the fold curve only where the answer
    needs it."""
    return _run_accepted(name, fn, jitted, args, statics, accept)[0]


def _with_jacobian_at(at):
    """The Jacobian of the inexact output leaves of `at(*args, out, *static)` w.r.t. every
    leaf of `args`, at a known output `out` (not differentiated)."""

    def jac(args, out, *static):
        leaves, treedef = jax.tree_util.tree_flatten(args)

        def g(*xs):
            y = at(*jax.tree_util.tree_unflatten(treedef, xs), out, *static)
            return [v for v in jax.tree_util.tree_leaves(y) if _inexact(v)]

        return jax.jacfwd(g, argnums=tuple(range(len(leaves))))(*leaves)

    return jac


def _contract(J, value, primals, tangents):
    """The output tangent: the Jacobian of each inexact leaf of `value` contracted with
    the tangents of the argument leaves (float0 zeros for the other leaves)."""
    out_leaves, out_tree = jax.tree_util.tree_flatten(value)
    t_out, k = [], 0
    for y in out_leaves:
        if not _inexact(y):
            t_out.append(np.zeros(np.shape(y), dtype=jax.dtypes.float0))
            continue
        t = sum(
            jnp.tensordot(J[k][j], t_j, axes=np.ndim(x_j))
            for j, (x_j, t_j) in enumerate(zip(primals, tangents))
        )
        t_out.append(t)
        k += 1
    return jax.tree_util.tree_unflatten(out_tree, t_out)


def run_differentiable(
    name: str, fn, jitted, args: tuple, statics_of, accept, tangent_at=None, runner=None
):
    """`run_first`, with derivatives that come from stored programs too.
    `statics_of(args)` gives the static configurations to try in turn; it is called with
    the concrete values where there are some (inside the derivative rule of an eager
    `jax.grad`, say), so that a choice made from the values (a thin layer needs no multiple
    shooting) holds under differentiation too; under a trace it should give one
    configuration that serves every value.

    Under a user's own `jax.grad` or `jax.jvp` (eager, not inside their `jit`) the
    arguments are tracers and `run` would trace the entry point in every process. Here the
    output is a `jax.custom_jvp` whose rule, called with the concrete primal values, runs
    the value's own stored program and then a small one for the Jacobian of its inexact
    leaves, by forward mode, contracted with the tangents:
    - `tangent_at[static] = (rule, point_like)`, where the value came from a configuration
      listed there: `rule(*args, point, *static)` gives the derivatives of `fn` at its
      known solution `point` (the implicit function theorem there, no search), stored as
      `name + "-tangent"`. The point is the output itself where `point_like` is None;
      otherwise what `runner` returned beside it (a thick layer's multiple-shooting
      unknowns, which the output does not hold), of the shapes `point_like(args, static)`
      gives (`prefetch`'s, or None), so that its program compiles while the value's run;
      an `Output` point_like: the output itself, of the shapes its `like` gives;
    - otherwise, or where the runner gave no point, the output and Jacobian of `fn`
      itself, stored as `name + "-jacobian"` (the search traced again: a larger program).
    `runner(args, static)`, where given, returns (output, point or None) on concrete
    arguments in place of `fn`'s program: the composition of smaller stored programs that
    the entry point's plain call runs (a thick threshold's anchor and chain), so that a
    derivative compiles no copy of them (the one program that embeds both: 28 s of
    compilation for a thick theta_stop, on 2 cores). Under `jit` or `vmap` the same
    functions are traced as usual."""
    leaves, treedef = jax.tree_util.tree_flatten(args)
    tangent_at = tangent_at or {}
    if name not in _JACOBIANS:
        jac = _with_jacobian(fn)
        n_static = len(statics_of(args)[0])  # the same for every call of one entry point
        _JACOBIANS[name] = (jac, jax.jit(jac, static_argnums=tuple(range(1, 1 + n_static))))
    jac, jac_jit = _JACOBIANS[name]

    @jax.custom_jvp
    def f(*xs):
        xs = jax.tree_util.tree_unflatten(treedef, xs)
        return run_first(name, fn, jitted, xs, statics_of(xs), accept)

    def tangent_program(static):
        key = (name, static)
        if key not in _TANGENTS:
            at = _with_jacobian_at(tangent_at[static][0])
            _TANGENTS[key] = (at, jax.jit(at, static_argnums=tuple(range(2, 2 + len(static)))))
        return _TANGENTS[key]

    def prefetch_tangent(xs, static):
        """Start compiling the tangent program of `static`'s rule (`prefetch`), where it
        has one and the shapes of its point are known."""
        rule = tangent_at.get(static)
        if rule is None:
            return
        if rule[1] is None:
            like = prefetch(name, fn, xs, static)
        else:
            like = (rule[1].like if isinstance(rule[1], Output) else rule[1])(xs, static)
        if like is not None:
            zeros = jax.tree_util.tree_map(lambda a: np.zeros(a.shape, a.dtype), like)
            prefetch(name + "-tangent", tangent_program(static)[0], (xs, zeros), static)

    def runner_with_tangent(xs, static):
        prefetch_tangent(xs, static)  # (compiled while the value's programs run)
        with _outside_transformations():  # a plain call: its own eager operations give
            return runner(xs, static)  # arrays, not tracers of the user's transformation

    def value_and_point(xs, statics):
        """The accepted output, the point its configuration's tangent rule takes (None
        where it has none) and that configuration."""
        if runner is not None and _concrete(jax.tree_util.tree_leaves(xs)):
            (value, point), static = first_accepted(
                runner_with_tangent, xs, statics, lambda out: accept(out[0])
            )
        else:
            prefetch_tangent(xs, statics[0])
            (value, static), point = _run_accepted(name, fn, jitted, xs, statics, accept), None
        rule = tangent_at.get(static)
        if rule is None:
            return value, None, static
        is_output = rule[1] is None or isinstance(rule[1], Output)
        return value, (value if is_output else point), static

    @f.defjvp
    def f_jvp(primals, tangents):
        xs = jax.tree_util.tree_unflatten(treedef, primals)
        statics = statics_of(xs)
        if len(statics) == 1 and statics[0] not in tangent_at:
            point, static = None, statics[0]  # (the Jacobian's program gives the value too)
        else:
            value, point, static = value_and_point(xs, statics)
        if point is not None:
            at, at_jit = tangent_program(static)
            J = run(name + "-tangent", at, at_jit, (xs, point), static)
        else:  # the configuration whose value was accepted (or the last)
            value, J = run(name + "-jacobian", jac, jac_jit, (xs,), static)
        return value, _contract(J, value, primals, tangents)

    return f(*leaves)


def inlined_copies(stablehlo: str, prefix: str = "diffeqsolve") -> dict:
    """Copies of each function of a lowered module (its StableHLO text) whose name starts
    with `prefix` once every call is inlined, as XLA inlines them before compiling: the sum
    over the call paths from `main` of the product of the call counts along each. A solve
    called from two places is compiled twice; the count is what a program's compilation
    time follows (`benchmarks/program_compile.py`, tests/test_program_size.py)."""
    heads = list(re.finditer(r"func\.func (?:private |public )?@([\w.\-]+)", stablehlo))
    calls = {}
    for i, m in enumerate(heads):
        end = heads[i + 1].start() if i + 1 < len(heads) else len(stablehlo)
        body = stablehlo[m.start() : end]
        calls[m.group(1)] = collections.Counter(re.findall(r"call @([\w.\-]+)", body))
    order, seen = [], set()

    def visit(f):  # post-order: callees before callers
        if f not in seen:
            seen.add(f)
            for g in calls.get(f, {}):
                visit(g)
            order.append(f)

    visit("main")
    copies = collections.Counter({"main": 1})
    for f in reversed(order):  # callers before callees
        for g, c in calls.get(f, {}).items():
            copies[g] += copies[f] * c
    return {f: n for f, n in copies.items() if f.startswith(prefix)}
