"""Numerical options: static configuration of the solvers (changing them recompiles)."""

import diffrax as dfx
import equinox as eqx


class Options(eqx.Module):
    """How jaxchute integrates and solves. All fields are static.

    **Arguments:**

    - `solver`: the diffrax solver for the shooting ODEs. Default `diffrax.Tsit5()`.
    - `rtol`, `atol`: tolerances of the adaptive step-size controller. The temperature
      variables are scaled by their top value, so `atol` is relative to it.
    - `max_steps`: bound on integrator steps; exhaustion is reported as
      `RESULTS.integration_failed`, never a hang. (It also sizes the dense-output buffer
      of the stability computation's profile: max_steps x 16 float64.)
    - `scan_rtol`, `scan_atol`: tolerances of the root scan's integrations (the looser of
      these and `rtol`, `atol` is used). The scan only needs the sign of F and where it
      turns; Newton refines each bracket it finds at `rtol`, `atol`, and a bracket that
      holds no root at that accuracy (its Newton correction does not vanish) is reported
      as not converged, never as a root. At rtol 1e-8, up to H = 80, F is within 2e-5
      of its relative value where the trajectory reaches the bottom (1e-6 at the 99th
      percentile), and within 3e-3 where it stops at t = 0 (F > 0 there: no roots).
    - `n_scan`: number of log-spaced trial top temperatures in the root scan, rounded up to
      a multiple of `refine_intervals * refine_points` (the scan evaluates batches of that
      size: 144 points by default).
    - `tH_min`, `tH_max`: range of the scan of the top temperature t(H).
    - `refine_levels`, `refine_intervals`, `refine_points`: adaptive refinement of the scan
      (levels x intervals x points extra evaluations) where narrow pairs of roots hide.
    - `refine_top_levels`: at most this many further refinements of the top of the root
      range (`refine_intervals` intervals from the one below the largest sign change up),
      each only while it still looks suspicious: the stable state sits there.
    - `hump_tops`: dips of |F| towards zero, between scan points of one sign, whose
      extremum is found (by regula falsi on dF/dx) to see whether F crosses zero there: a
      pair of roots narrower than the scan's spacing, just past the fold that created it.
    - `newton_iters`: maximum safeguarded-Newton iterations per bracketed root.
    - `n_cells`: cells of the finite-volume grid of the linear stability computation.
    - `fold_grid`: points of the coarse H (or theta) grid that brackets a fold (swept in
      ascending order up to the first stable state).
    - `fold_bisections`: bisections of that bracket before Newton.
    - `max_slope`: largest |dF/dlog tH| at a stable root that single shooting trusts; beyond
      it the result is flagged `ill_conditioned` (lower `H_switch` to use multiple shooting).
    - `H_max`: thickest layer `h_stop` searches for the fold: by single shooting up to
      `fold_H_switch`, along the fold curve by multiple shooting beyond. Angles whose H_stop
      lies beyond it return `inf` (status `beyond_range`).
    - `fold_iters`: maximum damped-Newton iterations on the 2x2 fold system.
    - `H_switch`: thickest layer solved by single shooting alone. Thicker layers are solved
      by multiple shooting: the roots found by single shooting at `H_switch` are continued in
      H to the requested thickness (see `jaxchute._multiple_shooting`). `inf` turns multiple
      shooting off (and keeps it out of compiled programs even for traced H).
    - `fold_H_switch`: thickest layer whose jamming threshold (`theta_stop`) is found by
      single shooting. The threshold of a thicker layer is the fold at `fold_H_switch`
      continued in H by multiple shooting, step by step along the fold curve: from a thin
      layer, where the stable branch's fold is unambiguous, rather than searched for at the
      thick layer itself, whose root landscape can be a staircase of narrow pairs (at the
      parameters that fits of experimental data reach, single shooting found no fold
      beyond H = 45). `theta_c` starts there too. `inf` keeps multiple shooting out.
    - `n_segments`: segments of the multiple-shooting grid, integrated in parallel: uniform
      in z but for finer segments in the top and bottom boundary layers (from 16 segments
      on, see `_multiple_shooting.node_zetas`); H / n_segments should stay below about 20
      grain diameters.
    - `ms_theta_lift`: degrees by which the single-shooting start of a thick layer is
      steeper than the requested angle (the continuation path then descends to it).
    - `ms_state_first_growth`, `ms_state_growth`: first and largest ratio of successive
      thicknesses in the adaptive continuation of a thick layer's stable state in H (from
      its single-shooting start); `ms_max_steps` bounds its steps.
    - `ms_first_growth`, `ms_growth`: the same for the continuations of the threshold (the
      fold) of thick layers.
    - `ms_iters`: maximum Newton iterations of multiple shooting per continuation step.
    """

    solver: dfx.AbstractSolver = eqx.field(static=True, default_factory=dfx.Tsit5)
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-12)
    max_steps: int = eqx.field(static=True, default=8192)
    scan_rtol: float = eqx.field(static=True, default=1e-8)
    scan_atol: float = eqx.field(static=True, default=1e-10)
    n_scan: int = eqx.field(static=True, default=128)
    tH_min: float = eqx.field(static=True, default=1e-10)
    tH_max: float = eqx.field(static=True, default=1e3)
    refine_levels: int = eqx.field(static=True, default=2)
    refine_top_levels: int = eqx.field(static=True, default=2)
    refine_intervals: int = eqx.field(static=True, default=6)
    refine_points: int = eqx.field(static=True, default=12)
    hump_tops: int = eqx.field(static=True, default=2)
    newton_iters: int = eqx.field(static=True, default=60)
    n_cells: int = eqx.field(static=True, default=128)
    fold_grid: int = eqx.field(static=True, default=12)
    fold_bisections: int = eqx.field(static=True, default=4)
    H_max: float = eqx.field(static=True, default=1000.0)
    fold_iters: int = eqx.field(static=True, default=40)
    max_slope: float = eqx.field(static=True, default=1e6)
    H_switch: float = eqx.field(static=True, default=80.0)
    fold_H_switch: float = eqx.field(static=True, default=40.0)
    n_segments: int = eqx.field(static=True, default=64)
    ms_theta_lift: float = eqx.field(static=True, default=2.0)
    ms_state_first_growth: float = eqx.field(static=True, default=2.0)
    ms_state_growth: float = eqx.field(static=True, default=4.0)
    ms_first_growth: float = eqx.field(static=True, default=1.1)
    ms_growth: float = eqx.field(static=True, default=2.0)
    ms_max_steps: int = eqx.field(static=True, default=40)
    ms_iters: int = eqx.field(static=True, default=20)
