"""Batched phase-diagram scans: jammed or flowing over arrays of (H, theta)."""

import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int
from tqdm import tqdm

from . import _missed_states
from . import _programs as programs
from ._bulk import theta_inf_rad
from ._inputs import inputs_valid, prepare, refuse_traced
from ._options import Options
from ._params import Params
from ._results import RESULTS
from ._states import may_be_thick, stable_state
from ._typing import Points


class PhaseDiagram(eqx.Module):
    """Classification of each (H, theta) point (arrays of the broadcast shape).

    `flowing`: a linearly stable flowing state exists. `tH`: its top temperature (NaN when
    jammed). `n_roots`: number of steady flowing states found (stable or not; one more where
    the second look found the stable state; for H > `Options.H_switch` 1 or 0, the stable
    state alone; 0 below theta_inf, where no state exists). `every_root_sought`: False
    where `n_roots` is known to leave states out: the thick layers above theta_inf (the
    stable state alone was sought) and the points where the second look found the stable
    state (the scan stepped over the fold that bore it, and over its unstable partner).
    `result`: status.
    """

    flowing: Bool[Array, "..."]
    tH: Float[Array, "..."]
    n_roots: Int[Array, "..."]
    result: RESULTS
    every_root_sought: Bool[Array, "..."]


def classify(H, theta_deg, params, options, max_roots, thick_path):
    flowing, tH, n_roots, result, every = stable_state(
        H, theta_deg, params, options, max_roots, thick_path
    )
    return PhaseDiagram(
        flowing=flowing, tH=tH, n_roots=n_roots, result=result, every_root_sought=every
    )


def _no_state(result) -> PhaseDiagram:
    return PhaseDiagram(
        flowing=jnp.asarray(False),
        tH=jnp.asarray(jnp.nan),
        n_roots=jnp.zeros((), dtype=int),
        result=result,
        every_root_sought=jnp.asarray(True),
    )


def _padding() -> PhaseDiagram:
    """What a padding lane of a chunk returns (dropped by `phase_diagram`)."""
    return _no_state(RESULTS.invalid_input)


def _below_bound() -> PhaseDiagram:
    """A point below the bulk bound theta_inf: jammed, and no steady state exists."""
    return _no_state(RESULTS.jammed)


def _skipped(below) -> PhaseDiagram:
    """A skipped lane's answer: `_below_bound` where `below`, else `_padding`."""
    return jax.tree_util.tree_map(lambda x, y: jnp.where(below, x, y), _below_bound(), _padding())


def _chunk_of(H, theta_deg, real, params, options, max_roots, thick_path, lanes):
    """One chunk: a `lax.map` over groups of `lanes` points (static), each group vmapped
    (evaluated in lock-step); `lanes` 1 is a `lax.map` over points.

    Two kinds of lane are skipped: a padding lane (`real` False), and a point below the
    bulk bound theta_inf, where heating is below dissipation at every depth of every layer,
    so no steady state exists at all (docs/model.md) and the point is jammed with no roots,
    every root sought. Why decide it before the scan: a thick layer there flows at its
    single-shooting start (theta + 2 deg), and its multiple-shooting continuation fails only
    at the fold, after 12 halved steps (0.2-0.4 s a point at the paper's parameters, from
    theta_stop(80) - 2 = 18.0 deg to theta_inf = 19.79 deg). The bound is computed once per
    chunk; 1e-9 deg below it is kept as a margin for its rounding.

    A group whose lanes are all skipped is not computed (`lax.cond` outside the `vmap`).
    In a group with a live lane, `vmap` would turn a per-lane `cond` into a select and
    compute the skipped lanes' own points: below theta_inf every loop of the thick path then
    ran to its limit in lock-step (6 points, 3 lanes, paper's parameters: 139 s against 4-7 ms
    sequentially, `benchmarks/lockstep_skips.py`). A skipped lane therefore computes a copy
    of a live lane of its group, whose cost the group pays anyway, and its answer is
    replaced."""
    bound_deg = jnp.rad2deg(theta_inf_rad(jax.lax.stop_gradient(params)))
    n = H.shape[0]
    width = max(1, min(lanes, n))
    n_groups = -(-n // width)
    pad = n_groups * width - n

    def grouped(a):
        return jnp.concatenate([a, jnp.zeros(pad, a.dtype)]).reshape(n_groups, width)

    def group(a):
        h, th, real_ = a
        below = (th < bound_deg - 1e-9) & jax.vmap(inputs_valid, (0, 0, None))(h, th, params)
        live = real_ & ~below
        k = jnp.argmax(live)  # a live lane whose point the skipped ones compute
        h, th = jnp.where(live, h, h[k]), jnp.where(live, th, th[k])
        point = lambda h_, th_: classify(h_, th_, params, options, max_roots, thick_path)  # noqa: E731
        skipped = jax.vmap(_skipped)(real_ & below)
        if width == 1:  # a point alone, not a vmap of one (its inner conds would be selects)
            computed = lambda: jax.tree_util.tree_map(lambda x: x[None], point(h[0], th[0]))  # noqa: E731
        else:
            computed = lambda: jax.vmap(point)(h, th)  # noqa: E731
        out = jax.lax.cond(jnp.any(live), computed, lambda: skipped)
        return jax.tree_util.tree_map(
            lambda x, y: jnp.where(jnp.reshape(live, (-1,) + (1,) * (x.ndim - 1)), x, y),
            out,
            skipped,
        )

    out = jax.lax.map(group, (grouped(H), grouped(theta_deg), grouped(real)))
    return jax.tree_util.tree_map(lambda x: x.reshape((n_groups * width,) + x.shape[2:])[:n], out)


def _chunk_points(n, chunk_size):
    """Points per compiled chunk: `chunk_size`, or for a smaller batch the next power of
    two (its padding lanes are skipped), so that batches of 3 and 4 points, say, share one
    program instead of compiling one each (about 9 s each on a 2-core CPU)."""
    return int(min(chunk_size, 1 << max(0, n - 1).bit_length()))


classify_chunk = eqx.filter_jit(_chunk_of)


def _default_lanes(device, chunk):
    """Points evaluated in lock-step: one on a CPU, where a vmapped lane waits for the
    slowest lane of its batch (while-loop trip counts differ from point to point; measured
    2x slower than sequential on 2 cores), the whole chunk on an accelerator."""
    return 1 if device.platform == "cpu" else chunk


def phase_diagram(
    H: Points,
    theta_deg: Points,
    params: Params = Params(),
    *,
    chunk_size: int = 256,
    max_roots: int = 8,
    options: Options = Options(),
    progress: bool = False,
    devices=None,
    lanes: int | None = None,
    second_look: bool = True,
) -> PhaseDiagram:
    """Jammed or flowing at every point of broadcast arrays `H` and `theta_deg`.

    No velocity and no profile is integrated. Each point's roots are bracketed as in
    `flowing_states`, but only the largest is refined and its stability computed (smaller
    ones only while no stable root is found). A layer thicker than `Options.H_switch` does
    so at its single-shooting start and continues the stable state by multiple shooting, as
    `flowing_states` does. `n_roots` is the number of steady states (for a thick layer 1 or
    0: its unstable states are not sought, `every_root_sought` is False). A point below
    the bulk bound `theta_inf` is jammed with no state, decided without a scan (no layer of
    any thickness has a steady state there; skipped like a padding lane).
    The flattened batch runs in chunks of `chunk_size` points through one compiled program
    (the last chunk is padded, so no chunk recompiles; a batch smaller than `chunk_size`
    is padded to the next power of two, so that small batches of different sizes share
    programs; a padding lane is skipped, or in lock-step computes a copy of a real point
    of its group: `_chunk_of`). With several
    devices the chunks are sharded across them round-robin: each chunk is placed on its device
    (`jax.sharding.make_single_device_sharding`) and all chunks are dispatched before any is
    awaited, so the devices work concurrently. (Each device runs its own copy of the
    executable: on GPUs JAX's persistent compilation cache shares one compilation between
    them, on forced host CPU devices each compiles.) GSPMD partitioning of one vmapped batch
    is not used: its vmapped while-loops deadlocked on forced host devices.

    **Arguments:**

    - `H`, `theta_deg`: arrays (broadcast together) of thicknesses and angles in degrees.
      Concrete values out of range raise `ValueError`.
    - `params`: a `jaxchute.Params`.
    - `chunk_size`: points per compiled batch.
    - `progress`: a progress bar of the chunks on stderr (tqdm), and a line per point of
      the second look.
    - `devices`: the devices to shard the chunks over; default `jax.local_devices()`.
    - `lanes`: points of a chunk evaluated in lock-step by `vmap` (the rest of the chunk is a
      sequential `lax.map` over such groups). Default: 1 on CPUs (vmapped while loops wait
      for their slowest lane), `chunk_size` on accelerators.
    - `second_look`: check every jammed verdict above theta_inf against the threshold
      theta_stop(H), and seek the stable state along its branch where the threshold says
      one exists (see `jaxchute._missed_states`; found: flowing, `n_roots` one more; sought
      in vain: `not_converged`). Each threshold is one `theta_stop` call (0.4 s for a thin
      layer, about 1 s beyond `Options.fold_H_switch`, after compilation), made from the
      thickest jammed point down and only where no thicker layer's threshold decides.
      False keeps the scan's verdicts, which can miss a narrow pair of roots.

    **Returns:** a `PhaseDiagram` of the broadcast shape. Never raises on a failed point: its
    `result` says what happened. Called under `jax.jit`, `jax.vmap` or `jax.grad`, raises
    `TypeError` (it places and reads its chunks from Python): there map
    `jaxchute.flowing_states` or `jaxchute.solve` over the points with `jax.vmap`.
    """
    refuse_traced(
        "phase_diagram",
        "under them map jaxchute.flowing_states or jaxchute.solve with jax.vmap",
        H, theta_deg, params,
    )  # fmt: skip
    H, theta_deg, params = prepare(H, theta_deg, params)
    H, theta_deg = jnp.broadcast_arrays(H, theta_deg)
    shape = H.shape
    flat_H, flat_th = H.ravel(), theta_deg.ravel()
    n = flat_H.shape[0]
    chunk = _chunk_points(n, max(1, chunk_size))
    n_chunks = -(-n // chunk)
    pad = n_chunks * chunk - n
    # padding lanes (skipped: `_chunk_of`) repeat a valid point; dropped below
    flat_H = jnp.concatenate([flat_H, jnp.full(pad, flat_H[0])])
    flat_th = jnp.concatenate([flat_th, jnp.full(pad, flat_th[0])])
    real = np.arange(n + pad) < n
    # one compiled variant for the whole scan: with multiple shooting iff any H needs it
    thick_path = may_be_thick(flat_H, options)
    devices = list(jax.local_devices() if devices is None else devices)
    outs = []
    for i in range(n_chunks):  # dispatch every chunk (asynchronous), then collect
        where = jax.sharding.make_single_device_sharding(devices[i % len(devices)])
        part = slice(i * chunk, (i + 1) * chunk)
        h, th, r, p = jax.device_put((flat_H[part], flat_th[part], real[part], params), where)
        device = devices[i % len(devices)]
        n_lanes = _default_lanes(device, chunk) if lanes is None else int(lanes)
        static = (options, max_roots, thick_path, max(1, n_lanes))
        outs.append(
            programs.run("phase_diagram", _chunk_of, classify_chunk, (h, th, r, p), static)
        )
    chunks = tqdm(
        outs, desc="[jaxchute] phase diagram", unit="chunk", disable=not progress, file=sys.stderr
    )
    host = [jax.device_get(out) for out in chunks]
    outs = jax.device_put(host, devices[0])
    joined = jax.tree_util.tree_map(lambda *a: jnp.concatenate(a)[:n].reshape(shape), *outs)
    if second_look:
        joined = _second_look(joined, flat_H[:n], flat_th[:n], params, options, progress)
    return joined


def _second_look(pd: PhaseDiagram, H, theta_deg, params, options, progress) -> PhaseDiagram:
    """The phase diagram after the second look at its jammed points (`_missed_states`)."""
    codes = np.asarray(pd.result._value).ravel()
    # no stable state among the roots found (too_many_roots: among the largest)
    jammed = (codes == RESULTS.jammed._value) | (
        (codes == RESULTS.too_many_roots._value) & ~np.asarray(pd.flowing).ravel()
    )
    look = _missed_states.second_look(
        np.asarray(H), np.asarray(theta_deg), params, options, jammed, progress
    )
    shape = pd.flowing.shape
    codes = np.where(look.found, RESULTS.successful._value, codes)
    codes = np.where(look.failed, RESULTS.not_converged._value, codes)
    found = jnp.asarray(look.found.reshape(shape))
    return PhaseDiagram(
        flowing=pd.flowing | found,
        tH=jnp.where(found, jnp.asarray(look.tH.reshape(shape)), pd.tH),
        n_roots=pd.n_roots + found.astype(pd.n_roots.dtype),
        result=eqx.tree_at(lambda r: r._value, pd.result, jnp.asarray(codes.reshape(shape))),
        # a state the scan missed: its unstable partner was missed with it (see above)
        every_root_sought=pd.every_root_sought & ~found,
    )
