"""The `jaxchute` command line (also `python -m jaxchute`).

Every argument is checked before anything is compiled or written (`_check_arguments`): a
bad one gives a one-line error naming its flag and exit code 2, and no output folder.
Besides the public API it uses the package's own argument checks, so that the CLI and the
library accept exactly the same values.

Exit codes: 0 done (a jammed layer is an answer), 1 no answer (a fit that did not
converge, a solve that failed: the message says which), 2 bad input. Results go to stdout
(a table, or JSON with `--format json`); progress and "wrote ..." lines go to stderr, and
`--quiet` silences them.
"""

import argparse
import csv
import importlib.metadata
import json
import os
import sys
import time

import numpy as np

EXIT_CODES = """exit codes:
  0  done (a jammed layer, or an infinite H_stop, is an answer)
  1  no answer: a fit that did not converge, a computation that failed (the message says why)
  2  bad input: a one-line message naming the flag; nothing is computed or written"""

FIG2_H = 40.0
FIG2_TEMPERATURE_ANGLES = (20.55, 20.90, 21.50, 22.50)
FIG2_DENSITY_ANGLES = (20.55, 20.90, 22.50, 24.50, 26.50)
A_V_NOTE = (
    "A_v is the coefficient of vmax = (2/3) A_v sqrt(sin theta) H**1.5 (velocities in units of "
    "k sqrt(g d), k = rho_c d^3/eta0). The paper calls it A_Bag and quotes A ~ 0.2; its two "
    "formulas cannot share one A_Bag (docs/model.md, correction 2), so this is the vmax-law "
    "coefficient, not the A_Bag of sigma = A_Bag gamma_dot**2."
)


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):  # one line, exit code 2
        sys.stderr.write(f"jaxchute: error: {message}\n")
        raise SystemExit(2)


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults shown after every option's help (but a flag's False, or no default); the
    epilog (exit codes) kept as written."""

    def _get_help_string(self, action):
        if action.default in (None, False) or action.required:
            return action.help
        return super()._get_help_string(action)


class _Failed(Exception):
    """No answer: `main` prints the message on one line and returns 1."""


_QUIET = False


def _version():
    try:
        return importlib.metadata.version("jaxchute")
    except importlib.metadata.PackageNotFoundError:  # a source tree, not installed
        return "0.0.0"


def _setup():
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxchute

    # compiled (and traced) programs are kept on disk: the second run of a command neither
    # compiles nor traces. JAXCHUTE_CACHE_DIR moves the cache; JAXCHUTE_CACHE_DIR="" (empty)
    # switches it off.
    if os.environ.get("JAXCHUTE_CACHE_DIR", None) != "":
        jaxchute.enable_compilation_cache()
    return jaxchute


def _progress(msg):
    if not _QUIET:
        sys.stderr.write(f"[jaxchute] {msg}\n")
        sys.stderr.flush()


def _steps(items, what):
    """`items` with a progress bar and ETA on stderr (tqdm), unless `--quiet`."""
    from tqdm import tqdm

    return tqdm(items, desc=f"[jaxchute] {what}", disable=_QUIET, leave=False, file=sys.stderr)


def _print_json(obj):
    from ._fit import _strict

    print(json.dumps(_strict(obj), indent=2))


_ANSWERS = ("successful", "jammed", "too_many_roots", "beyond_range")


def _failures(result):
    """The statuses of a (batched) result that are not answers, by name."""
    from ._results import names

    return sorted({n for n in names(result) if n not in _ANSWERS})


def _params_from(args, jc):
    for name in ("a", "b", "beta", "alpha0", "z0", "k"):  # one at a time: name the flag
        try:
            jc.Params(**{name: getattr(args, name)})
        except ValueError as e:
            raise ValueError(f"argument --{name}: {e}") from None
    return jc.Params(
        a=args.a,
        b=args.b,
        beta=args.beta,
        alpha0=args.alpha0,
        z0=args.z0,
        k=args.k,
        momentum=args.momentum,
    )


def _add_params(p):
    g = p.add_argument_group("model parameters (defaults: the paper's)")
    g.add_argument("--a", type=float, default=1.3, help="viscous heating, > 0")
    g.add_argument("--b", type=float, default=0.111, help="collisional dissipation, > 0")
    g.add_argument("--beta", type=float, default=1.5, help="viscosity exponent, >= 1")
    g.add_argument(
        "--alpha0", type=float, default=0.05, help="free volume of the crossover, in (0, 1)"
    )
    g.add_argument("--z0", type=float, default=0.5, help="top pressure depth p0/cos(theta), > 0")
    g.add_argument(
        "--k", type=float, default=1.0, help="velocity scale rho_c d^3/eta0 (velocities only)"
    )
    g.add_argument(
        "--momentum",
        choices=("consistent", "printed"),
        default="consistent",
        help="momentum balance: dp/dz = -cos(theta) p/(p+t), or the paper's misprint",
    )


def _add_common(p, formats=True):
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    if formats:
        p.add_argument(
            "--format",
            choices=("text", "json"),
            default="text",
            help="what stdout gets: a table, or one JSON document",
        )


def _write_csv(path, columns):
    names = list(columns)
    rows = zip(*[np.asarray(columns[n]) for n in names])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for r in rows:
            w.writerow([f"{x:.12g}" for x in r])


def _profile_columns(sol):
    cols = {"z": sol.z, "t": sol.t, "phi": sol.phi, "p": sol.p, "sigma": sol.sigma}
    if sol.v is not None:
        cols["v"] = sol.v
    return cols


def _state_rows(jc, states, sol, H, theta, params):
    """One dict per root of `states` (the stable state's profile is `sol`'s)."""
    thick = H > jc.Options().H_switch  # multiple shooting: the one root is sol's
    rows = []
    for i in range(int(states.n_roots)):
        pr = sol if thick else jc.profiles(states.tH[i], H, theta, params)
        rows.append(
            {
                "tH": float(states.tH[i]),
                "t0": float(pr.t[0]),
                "phi0": float(pr.phi[0]),
                "phiH": float(pr.phi[-1]),
                "vmax": float(pr.v[-1]),
                "max_eigenvalue": float(states.max_eigenvalue[i]),
                "stable": bool(states.stable[i]),
            }
        )
    return rows


def cmd_state(args):
    jc = _setup()
    from jaxchute import plot

    params = args.params
    t0 = time.perf_counter()
    sol = jc.solve(args.H, args.theta, params, throw=False)
    states = sol.states  # every root, found once by the solve
    rows = _state_rows(jc, states, sol, args.H, args.theta, params)
    status = jc.result_names(states.result)[0]
    if args.format == "json":
        _print_json(
            {
                "H": args.H,
                "theta_deg": args.theta,
                "params": _values(params),
                "status": status,
                "message": jc.result_messages(states.result)[0],
                "n_roots": len(rows),
                "every_root_sought": bool(states.every_root_sought),
                "roots": rows,
                "flowing": bool(sol.flowing),
                "stable_tH": float(sol.tH) if sol.flowing else None,
            }
        )
    else:
        print(
            f"H = {args.H:g}, theta = {args.theta:g} deg: {len(rows)} flowing-state root(s); "
            f"status: {jc.result_messages(states.result)[0]}"
        )
        if args.H > jc.Options().H_switch:
            print(
                f"(H > H_switch = {jc.Options().H_switch:g}: multiple shooting continues the "
                "stable state alone; the unstable states were not sought)"
            )
        elif not bool(states.every_root_sought):
            print(
                "(the root scan stepped over a fold: the stable state was found along its "
                "branch, its unstable partner is not listed)"
            )
        head = ("tH", "t(0)", "phi(0)", "phi(H)", "vmax", "max Re lam")
        print(" ".join(f"{h:>{w}}" for h, w in zip(head, (12, 12, 9, 9, 12, 11))) + " stable")
        for r in rows:
            print(
                f"{r['tH']:12.6e} {r['t0']:12.6e} {r['phi0']:9.6f} {r['phiH']:9.6f} "
                f"{r['vmax']:12.6e} {r['max_eigenvalue']:11.4e} {'yes' if r['stable'] else 'no'}"
            )
        print(
            "jammed (only t = 0 is stable)"
            if not sol.flowing
            else f"stable flowing state: tH = {float(sol.tH):.10g}, vmax = {float(sol.v[-1]):.10g}"
        )
    _progress(f"done in {time.perf_counter() - t0:.1f} s (including compilation)")
    failed = _failures(sol.result)
    if failed:
        raise _Failed(f"no answer at H = {args.H:g}, theta = {args.theta:g} deg: {failed[0]}")
    if args.out and sol.flowing:
        os.makedirs(args.out, exist_ok=True)
        stem = os.path.join(args.out, f"state_H{args.H:g}_theta{args.theta:g}")
        _write_csv(stem + ".csv", _profile_columns(sol))
        plot.profiles_figure(
            [sol],
            [f"{args.theta:g} deg"],
            stem + ".png",
            f"Stable state, H = {args.H:g}, theta = {args.theta:g} deg",
        )
        _progress(f"wrote {stem}.csv and {stem}.png")
    return 0


PHASE_MAP_H = (1.5, 60.0, 20)  # geomspace: the reproduce command's phase-diagram grid
PHASE_MAP_THETA = "19.8:29.8:0.5"


def _fig2_entry(th, H, sol, names):
    st = sol.states
    n = int(st.n_roots)
    entry = {
        "theta_deg": th,
        "flowing": bool(sol.flowing),
        "status": names(sol.result)[0],
        "roots_tH": [float(x) for x in st.tH[:n]],
        "roots_stable": [bool(x) for x in st.stable[:n]],
        "roots_max_eigenvalue": [float(x) for x in st.max_eigenvalue[:n]],
    }
    if sol.flowing:
        s = np.asarray(sol.z) / H
        v = np.asarray(sol.v)
        vmax = float(v[-1])
        entry.update(
            tH=float(sol.tH),
            t0=float(sol.t[0]),
            phi0=float(sol.phi[0]),
            phiH=float(sol.phi[-1]),
            vmax=vmax,
            A_v=vmax / ((2.0 / 3.0) * np.sqrt(np.sin(np.deg2rad(th))) * H**1.5),
            bagnold_max_abs_dev=float(np.max(np.abs(v / vmax - (1 - (1 - s) ** 1.5)))),
            max_eigenvalue=float(sol.max_eigenvalue),
        )
    return entry


def cmd_reproduce(args):
    jc = _setup()
    from jaxchute import plot

    os.makedirs(args.out, exist_ok=True)
    params = jc.Params()
    H = FIG2_H
    angles = sorted(set(FIG2_TEMPERATURE_ANGLES + FIG2_DENSITY_ANGLES))
    summary = {"H": H, "params": _values(params), "A_v_note": A_V_NOTE, "states": []}
    t_start = time.perf_counter()
    sols = {}
    for th in _steps(angles, f"stable states at H = {H:g}"):
        sols[th] = sol = jc.solve(H, th, params, throw=False)
        summary["states"].append(_fig2_entry(th, H, sol, jc.result_names))
        _write_csv(os.path.join(args.out, f"fig2_profile_theta{th:g}.csv"), _profile_columns(sol))
    flowing = lambda ths: [(th, sols[th]) for th in ths if bool(sols[th].flowing)]  # noqa: E731
    plot.fig2_figure(
        flowing(FIG2_TEMPERATURE_ANGLES),
        flowing(FIG2_DENSITY_ANGLES),
        H,
        os.path.join(args.out, "fig2_profiles.png"),
    )
    plot.velocity_figure(flowing(angles), H, os.path.join(args.out, "velocity_bagnold.png"))
    summary.update(_reproduce_threshold(jc, plot, params, args.out))
    summary["phase_diagram"] = _reproduce_phase_map(jc, plot, params, args.out, summary)
    summary["wall_time_s"] = time.perf_counter() - t_start
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    if args.format == "json":
        _print_json(summary)
    else:
        _print_reproduce(summary)
    _progress(
        f"wrote {args.out}/: fig1_hstop.png, fig2_profiles.png, velocity_bagnold.png, "
        f"vmax_scaling.png, flow_rule.png, phase_diagram.png, summary.json and CSVs "
        f"in {summary['wall_time_s']:.0f} s"
    )
    failed = sorted({e["status"] for e in summary["states"]} - set(_ANSWERS))
    if failed:
        raise _Failed(f"some stable states were not found: {', '.join(failed)}")
    return 0


def _print_reproduce(summary):
    print(
        f"{'theta':>6} {'tH':>10} {'t(0)':>10} {'phi(0)':>8} {'phi(H)':>8} {'vmax':>10} {'A_v':>7}"
    )
    for e in summary["states"]:
        if e["flowing"]:
            print(
                f"{e['theta_deg']:6.2f} {e['tH']:10.5f} {e['t0']:10.5f} {e['phi0']:8.5f} "
                f"{e['phiH']:8.5f} {e['vmax']:10.4f} {e['A_v']:7.4f}"
            )
        else:
            print(f"{e['theta_deg']:6.2f} {e['status']}")
    print(
        f"theta_inf = {summary['theta_inf_deg']:.6f} deg, theta_c = "
        f"{summary['theta_c_deg']:.7f} +- {summary['theta_c_error_deg']:.1e} deg"
    )
    for th in (21.0, 22.0, 25.0, 30.0):
        i = summary["hstop_curve"]["theta_deg"].index(th)
        print(f"H_stop({th:g} deg) = {summary['hstop_curve']['H_stop'][i]:.8g}")
    pm = summary["phase_diagram"]
    print(
        f"phase diagram: {pm['n_flowing']} of {pm['n_points']} points flow; "
        f"{pm['n_disagree']} disagree with H_stop(theta)"
    )


def _reproduce_phase_map(jc, plot, params, out_dir, summary):
    """The (H, theta) map of jammed and flowing points, drawn under the H_stop curve: each
    point is classified by its own states, the curve comes from the folds, and the summary
    counts where the two disagree (a point on the wrong side of the curve)."""
    Hs = np.geomspace(*PHASE_MAP_H)
    thetas = _parse_values(PHASE_MAP_THETA, "theta", "theta")
    HH, TT = np.meshgrid(Hs, thetas, indexing="ij")
    _progress(f"phase diagram: {HH.size} points...")
    pd = jc.phase_diagram(HH, TT, params, progress=not _QUIET)
    curve = summary["hstop_curve"]
    th_c = np.asarray(curve["theta_deg"])
    hs_c = np.array([np.inf if h is None else h for h in curve["H_stop"]])
    # the curve's H_stop at each column's angle (angles outside it: no comparison)
    inside = (TT >= th_c.min()) & (TT <= th_c.max())
    expected = HH > np.exp(np.interp(TT, th_c, np.log(np.minimum(hs_c, 1e300))))
    flowing = np.asarray(pd.flowing)
    # points within 2 % of the curve are left out of the comparison (interpolated curve)
    near = np.abs(np.log(HH) - np.interp(TT, th_c, np.log(np.minimum(hs_c, 1e300)))) < 0.02
    disagree = inside & ~near & (flowing != expected)
    plot.phase_map_figure(
        Hs,
        thetas,
        pd.n_roots,
        pd.flowing,
        os.path.join(out_dir, "phase_diagram.png"),
        hstop=(th_c, hs_c),
        every_root_sought=pd.every_root_sought,
    )
    return {
        "H": Hs.tolist(),
        "theta_deg": thetas.tolist(),
        "n_points": int(HH.size),
        "n_flowing": int(flowing.sum()),
        "n_disagree": int(disagree.sum()),
        "statuses": sorted(set(jc.result_names(pd.result))),
    }


def _parse_values(text, name, kind):
    """`START:STOP:STEP` (STOP included when the steps reach it), `V1,V2,...` or one
    value: the angles (kind "theta", degrees) or thicknesses (kind "H") of flag --name."""
    from ._inputs import check_H, check_theta  # after _setup: jaxchute needs x64 first

    flag = f"argument --{name}"
    try:
        if ":" in text:
            a, b, c = (float(x) for x in text.split(":"))
        else:
            values = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise ValueError(f"{flag} must be START:STOP:STEP or V1,V2,..., got {text!r}") from None
    if ":" in text:
        if not np.all(np.isfinite((a, b, c))):
            raise ValueError(f"{flag} must be finite, got {text!r}")
        if c <= 0 or b < a:
            raise ValueError(f"{flag}: need START <= STOP and STEP > 0, got {text!r}")
        values = np.round(np.arange(a, b + 0.5 * c, c), 10)
    (check_theta if kind == "theta" else check_H)(values, flag)
    return values


def _check_arguments(args, jc):
    """Every argument of the command, parsed and range-checked (the parsed values are kept
    on `args`). Raises `ValueError` naming the flag, before any compilation."""
    from ._fit import check_free
    from ._inputs import check_H, check_theta

    out = getattr(args, "out", None)
    if out and os.path.exists(out) and not os.path.isdir(out):
        raise ValueError(f"argument --out = {out!r} is an existing file, not a folder")
    if hasattr(args, "a"):
        args.params = _params_from(args, jc)
    if args.command == "state":
        check_H(args.H, "argument --H")
        check_theta(args.theta, "argument --theta")
    if args.command in ("phase-diagram", "sensitivity"):
        args.thetas = _parse_values(args.theta, "theta", "theta")
    if args.command == "phase-diagram" and args.H:
        args.Hs = _parse_values(args.H, "H", "H")
    if args.command == "fit":
        d = args.grain_diameter_mm
        try:  # its errors name the file and line
            args.dataset = jc.load_hstop_csv(args.data, grain_diameter_mm=d)
        except ValueError as e:
            if d is not None and ("grain diameter" in str(e) or "grain_diameter_mm =" in str(e)):
                raise ValueError(f"argument --grain-diameter-mm = {d}: {e}") from None
            raise
        try:
            args.free = check_free(_free_list(args.free))
        except ValueError as e:
            raise ValueError(f"argument --free: {e}") from None
        if args.max_steps < 1:
            raise ValueError(f"argument --max-steps = {args.max_steps} must be >= 1")
        if args.starts < 1:
            raise ValueError(f"argument --starts = {args.starts} must be >= 1")
        if not args.start_factor > 1.0:
            raise ValueError(f"argument --start-factor = {args.start_factor} must be > 1")
        args.priors = _prior_list(args.prior, args.free)


def _prior_list(items, free):
    """`--prior name=mean:sigma` (repeatable) -> {name: (mean, sigma)}, checked."""
    from ._fit import _check_prior

    prior = {}
    for item in items or ():
        name, _, rest = item.partition("=")
        mean, _, sigma = rest.partition(":")
        try:
            prior[name.strip()] = (float(mean), float(sigma))
        except ValueError:
            raise ValueError(
                f"argument --prior: {item!r} is not name=mean:sigma (e.g. beta=1.5:0.3)"
            ) from None
    try:
        return _check_prior(prior, free)
    except ValueError as e:
        raise ValueError(f"argument --prior: {e}") from None


def _threshold_outputs(jc, plot, params, thetas, out_dir, stem):
    t0 = time.perf_counter()
    _progress(f"H_stop curve at {len(thetas)} angles (continuation)...")
    curve = jc.hstop_curve(thetas, params, full_output=True, throw=False)
    t_curve = time.perf_counter() - t0
    _progress(f"  done in {t_curve:.1f} s; thick-layer limit theta_c...")
    lim = jc.theta_c(params)
    t_inf = float(jc.theta_inf(params))
    _progress("  the fold curve from H = 2 to 1000 (arclength continuation)...")
    fold = jc.threshold_curve(params, throw=False)
    _write_csv(
        os.path.join(out_dir, stem + ".csv"),
        {"theta_deg": thetas, "H_stop": curve.H_stop, "tH": curve.tH},
    )
    with open(os.path.join(out_dir, stem + "_status.txt"), "w") as f:
        for th, st in zip(thetas, jc.result_names(curve.result)):
            f.write(f"{th:g}\t{st}\n")
    _write_csv(os.path.join(out_dir, stem + "_fold_curve.csv"), _fold_columns(fold))
    plot.hstop_figure(
        thetas,
        curve.H_stop,
        t_inf,
        float(lim.theta_c_deg),
        os.path.join(out_dir, stem + ".png"),
        fold_curve=fold,
    )
    return curve, lim, t_inf, t_curve, fold


def _fold_columns(fold):
    """The columns of a `ThresholdCurve` for its CSV (flags as 0/1)."""
    names = ("H", "theta_stop_deg", "tH", "birth", "cusp", "theta_turn", "H_turn")
    names += ("multiple_shooting", "threshold")  # (threshold last: added 2026-12-18)
    return {n: np.asarray(getattr(fold, n), dtype=float) for n in names}


def _fold_summary(jc, fold):
    """What the JSON summary says about the threshold curve."""
    return {
        "status": jc.result_names(fold.result)[0],
        "n_points": int(fold.H.shape[0]),
        "H_last": float(fold.H[-1]) if fold.H.shape[0] else None,
        "theta_stop_deg_last": float(fold.theta_stop_deg[-1]) if fold.H.shape[0] else None,
        "n_cusps": int(np.sum(np.asarray(fold.cusp))),
        "n_turning_points": int(np.sum(np.asarray(fold.theta_turn | fold.H_turn))),
    }


def _reproduce_threshold(jc, plot, params, out_dir):
    thetas = _parse_values("20.2:30:0.2", "theta", "theta")
    curve, lim, t_inf, t_curve, fold = _threshold_outputs(
        jc, plot, params, thetas, out_dir, "fig1_hstop"
    )
    H_stop = dict(zip(np.round(thetas, 6), np.asarray(curve.H_stop)))
    vmax_rows, rule_rows, rows_json = [], [], []
    angles = (22.0, 24.0, 26.0, 28.0)
    for th in _steps(angles, "velocity scaling"):
        hs = float(H_stop[np.round(th, 6)])
        Hs = np.geomspace(1.5 * hs, 60.0, 8)
        vmax, ubar = [], []
        for H in Hs:
            sol = jc.solve(H, th, params, throw=False)
            v = np.asarray(sol.v)
            vmax.append(float(v[-1]))
            ubar.append(float(np.trapezoid(v, np.asarray(sol.z)) / H))
        vmax = np.array(vmax)
        x = (2.0 / 3.0) * np.sqrt(np.sin(np.deg2rad(th))) * Hs**1.5
        A_v = float(np.sum(x * vmax) / np.sum(x * x))
        vmax_rows.append((th, Hs, vmax, A_v))
        rule_rows.append((th, Hs / hs, np.array(ubar) / np.sqrt(Hs)))
        rows_json.append(
            {
                "theta_deg": th,
                "H_stop": hs,
                "H": Hs.tolist(),
                "vmax": vmax.tolist(),
                "u_mean": ubar,
                "A_v": A_v,
                "A_v_fit_max_rel_dev": float(np.max(np.abs(A_v * x / vmax - 1))),
            }
        )
    plot.vmax_figure(vmax_rows, os.path.join(out_dir, "vmax_scaling.png"))
    plot.flow_rule_figure(rule_rows, os.path.join(out_dir, "flow_rule.png"), k=float(params.k))
    fin = np.isfinite(np.asarray(curve.H_stop))
    return {
        "theta_inf_deg": t_inf,
        "theta_c_deg": float(lim.theta_c_deg),
        "theta_c_error_deg": float(lim.error_deg),
        "theta_c_from": {
            "H": np.asarray(lim.H).tolist(),
            "theta_stop_deg": np.asarray(lim.theta_stop_deg).tolist(),
            "method": "theta_stop by multiple shooting; theta_c = theta_stop(max H), error = "
            "change from the previous H",
        },
        "hstop_curve": {
            "theta_deg": thetas.tolist(),
            "H_stop": [float(h) if np.isfinite(h) else None for h in np.asarray(curve.H_stop)],
            "status": jc.result_names(curve.result),
            "n_finite": int(fin.sum()),
            "wall_time_s": t_curve,
        },
        "threshold_curve": _fold_summary(jc, fold),
        "velocity_scaling": rows_json,
    }


def cmd_phase_diagram(args):
    jc = _setup()
    from jaxchute import plot

    params, thetas = args.params, args.thetas
    os.makedirs(args.out, exist_ok=True)
    curve, lim, t_inf, _, fold = _threshold_outputs(jc, plot, params, thetas, args.out, "hstop")
    H_stop = np.asarray(curve.H_stop)
    result = {
        "params": _values(params),
        "theta_inf_deg": t_inf,
        "theta_c_deg": float(lim.theta_c_deg),
        "theta_c_error_deg": float(lim.error_deg),
        "hstop": {
            "theta_deg": thetas.tolist(),
            "H_stop": H_stop.tolist(),
            "status": jc.result_names(curve.result),
        },
        "threshold_curve": _fold_summary(jc, fold),
    }
    failed = _failures(curve.result)
    if args.H:
        HH, TT = np.meshgrid(args.Hs, thetas, indexing="ij")
        _progress(f"phase diagram: {HH.size} points")
        pd = jc.phase_diagram(HH, TT, params, progress=not _QUIET)
        columns = {
            "H": HH.ravel(),
            "theta_deg": TT.ravel(),
            "flowing": np.asarray(pd.flowing).ravel().astype(float),
            "tH": np.asarray(pd.tH).ravel(),
            "n_roots": np.asarray(pd.n_roots).ravel().astype(float),
            "every_root_sought": np.asarray(pd.every_root_sought).ravel().astype(float),
        }
        _write_csv(os.path.join(args.out, "phase_diagram.csv"), columns)
        plot.phase_map_figure(
            args.Hs,
            thetas,
            pd.n_roots,
            pd.flowing,
            os.path.join(args.out, "phase_diagram.png"),
            hstop=(thetas, H_stop),
            every_root_sought=pd.every_root_sought,
        )
        result["phase_diagram"] = {k: np.asarray(v).tolist() for k, v in columns.items()}
        result["phase_diagram"]["status"] = jc.result_names(pd.result)
        failed += _failures(pd.result)
    if args.format == "json":
        _print_json(result)
    else:
        print(
            f"theta_inf = {t_inf:.6f} deg (bulk bound); theta_c = {float(lim.theta_c_deg):.7f} "
            f"+- {float(lim.error_deg):.1e} deg (thick-layer limit: theta_stop at H = 1000)"
        )
        for th, h, st in zip(thetas, H_stop, result["hstop"]["status"]):
            print(
                f"  theta = {th:7.3f} deg   H_stop = {h:.8g}"
                + ("" if st == "successful" else f"   ({st})")
            )
        tc = result["threshold_curve"]
        if tc["n_points"]:
            print(
                f"threshold curve (arclength): {tc['n_points']} points to H = "
                f"{tc['H_last']:g}, theta_stop there {tc['theta_stop_deg_last']:.7f} deg, "
                f"{tc['n_cusps']} cusps, {tc['n_turning_points']} turning points "
                f"({tc['status']})"
            )
        if args.H:
            n = int(np.sum(columns["flowing"]))
            print(f"phase diagram: {n} of {HH.size} points flow")
    _progress(
        f"wrote {args.out}/hstop.csv, hstop.png, hstop_fold_curve.csv"
        + (" and phase_diagram.*" if args.H else "")
    )
    if failed:
        raise _Failed(
            f"some points have no answer ({', '.join(sorted(set(failed)))}): see {args.out}"
        )
    return 0


def _sensitivity_outputs(jc, plot, params, thetas, out_dir, title, names=None):
    sens = jc.sensitivity(thetas, params)
    cols = {"theta_deg": thetas, "H_stop": np.asarray(sens.H_stop)}
    for name, d in sens.derivative.items():
        cols[f"dH_d{name}"] = d
    for name, e in sens.elasticity.items():
        cols[f"elasticity_{name}"] = e
    _write_csv(os.path.join(out_dir, "sensitivity.csv"), cols)
    plot.sensitivity_figure(sens, os.path.join(out_dir, "sensitivity.png"), title, names)
    return sens


def _free_list(text):
    return tuple(x.strip() for x in text.split(",") if x.strip())


def cmd_fit(args):
    jc = _setup()
    from jaxchute import plot

    data, params0, free = args.dataset, args.params, args.free
    stem = os.path.splitext(os.path.basename(args.data))[0]
    out_dir = args.out or os.path.join("fit_" + stem)
    _progress(
        f"fitting {', '.join(free)} to {len(data)} points of {data.name} "
        f"({args.residual} residual); compiling the solver first (about a minute, cached)..."
    )
    if not args.no_intervals:
        _progress("then profile-likelihood intervals (--no-intervals skips them)")
    res = jc.fit(
        data,
        params0,
        free,
        residual=args.residual,
        prior=args.priors,
        max_steps=args.max_steps,
        intervals=not args.no_intervals,
        starts=args.starts if args.starts > 1 else None,
        start_factor=args.start_factor,
        progress=not _QUIET,
    )
    _progress(f"{res.message}; {res.n_steps} steps in {res.wall_time:.1f} s")
    lo = max(res.theta_inf_deg + 0.1, float(data.theta_deg.min()) - 0.5)
    hi = float(data.theta_deg.max()) + 1.0
    thetas = np.linspace(lo, hi, 64)
    _progress("H_stop curves (start and fit) and sensitivities along them...")
    curve = np.asarray(jc.hstop_curve(thetas, res.params, throw=False))
    start = np.asarray(jc.hstop_curve(thetas, params0, throw=False))
    summary = res.to_dict()
    summary["data_file"] = args.data
    summary["start"] = _values(params0)
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "fit.json"), "w") as f:
        json.dump(summary, f, indent=2)
    _write_csv(
        os.path.join(out_dir, "fit_curve.csv"),
        {"theta_deg": thetas, "H_stop_fit": curve, "H_stop_start": start},
    )
    plot.fit_figure(res, thetas, curve, start, os.path.join(out_dir, "fit.png"))
    plot.loss_figure(res.loss_history, os.path.join(out_dir, "loss.png"), res)
    if res.profiles:
        plot.profile_figure(res, os.path.join(out_dir, "profiles.png"))
    _sensitivity_outputs(
        jc, plot, res.params, thetas, out_dir, f"sensitivity at the fit to {stem}", free
    )
    if args.format == "json":
        _print_json(summary)
    else:
        print(res)
    figures = "fit.png, loss.png, sensitivity.png" + (", profiles.png" if res.profiles else "")
    _progress(f"wrote {out_dir}/fit.json, {figures}")
    if not res.converged:
        raise _Failed(f"the fit did not converge: {res.message}")
    return 0


def _values(params):
    return {n: float(getattr(params, n)) for n in ("a", "b", "beta", "alpha0", "z0", "k")}


def cmd_sensitivity(args):
    jc = _setup()
    from jaxchute import plot

    params, thetas = args.params, args.thetas
    os.makedirs(args.out, exist_ok=True)
    _progress(f"H_stop and its derivatives at {len(thetas)} angles...")
    sens = _sensitivity_outputs(jc, plot, params, thetas, args.out, "sensitivity of H_stop")
    if args.format == "json":
        _print_json(
            {
                "params": _values(params),
                "theta_deg": thetas.tolist(),
                "H_stop": np.asarray(sens.H_stop).tolist(),
                "status": jc.result_names(sens.result),
                "derivative": {n: np.asarray(d).tolist() for n, d in sens.derivative.items()},
                "elasticity": {n: np.asarray(e).tolist() for n, e in sens.elasticity.items()},
            }
        )
    else:
        for i, th in enumerate(thetas):
            es = "  ".join(f"{n} {sens.elasticity[n][i]:+.3f}" for n in sens.elasticity)
            print(f"  theta = {th:7.3f}  H_stop = {float(sens.H_stop[i]):.6g}  elasticities: {es}")
    _progress(f"wrote {args.out}/sensitivity.csv, sensitivity.png")
    failed = _failures(sens.result)
    if failed:
        raise _Failed(f"some angles have no answer ({', '.join(failed)}): see {args.out}")
    return 0


def build_parser():
    p = _Parser(
        prog="jaxchute",
        description="Granular chute flow: the Bocquet-Errami-Lubensky kinetic-hydrodynamic\n"
        "model (PRL 89, 184301, 2002). Lengths in grain diameters, angles in degrees.",
        epilog=EXIT_CODES,
    )
    p.add_argument("--version", action="version", version=f"jaxchute {_version()}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("state", help="every flowing state at one (H, theta)", epilog=EXIT_CODES)
    s.add_argument("--H", type=float, required=True, help="thickness, grain diameters")
    s.add_argument("--theta", type=float, required=True, help="inclination, degrees")
    s.add_argument("--out", help="folder for the stable state's CSV and PNG (none: no files)")
    _add_common(s)
    _add_params(s)
    s.set_defaults(func=cmd_state)

    d = sub.add_parser(
        "phase-diagram", help="H_stop(theta) and an (H, theta) map", epilog=EXIT_CODES
    )
    d.add_argument("--theta", required=True, help="angles: START:STOP:STEP or V1,V2,... (deg)")
    d.add_argument(
        "--H", help="thicknesses of the map: START:STOP:STEP or V1,V2,... (none: no map)"
    )
    d.add_argument("--out", default="phase", help="output folder")
    _add_common(d)
    _add_params(d)
    d.set_defaults(func=cmd_phase_diagram)

    f = sub.add_parser("fit", help="fit parameters to an H_stop(theta) CSV", epilog=EXIT_CODES)
    f.add_argument(
        "data",
        help="CSV with columns theta_deg,H_stop[,sigma_theta_deg,sigma_H] (grain diameters)"
        " or theta_deg,H_stop_mm[,sigma_H_mm] (millimetres)",
    )
    f.add_argument(
        "--free",
        default="b,z0",
        help="parameters to fit, among a,b,beta,alpha0,z0 (b,z0: what H_stop data determine;"
        " the report says whether more are)",
    )
    f.add_argument(
        "--residual",
        choices=("theta", "H"),
        default="theta",
        help="misfit in angle, theta_stop(H_i) - theta_i, or in log H_stop",
    )
    f.add_argument(
        "--prior",
        action="append",
        metavar="NAME=MEAN:SIGMA",
        help="a Gaussian prior on a free parameter, e.g. beta=1.5:0.3 (repeatable)",
    )
    f.add_argument(
        "--no-intervals", action="store_true", help="skip the profile-likelihood intervals"
    )
    f.add_argument(
        "--grain-diameter-mm",
        type=float,
        help="grain diameter of a file in mm (column H_stop_mm), if the file does not give it"
        " (a line '# grain_diameter_mm: 0.5' or a column)",
    )
    f.add_argument("--max-steps", type=int, default=300, help="most optimiser steps")
    f.add_argument(
        "--starts",
        type=int,
        default=1,
        help="multi-start: descend from the start and N - 1 points drawn around it, in one"
        " batched program, and report where each ended",
    )
    f.add_argument(
        "--start-factor",
        type=float,
        default=3.0,
        help="with --starts: each free parameter drawn up to this factor from its start",
    )
    f.add_argument("--out", help="output folder (default: fit_<data file stem>)")
    _add_common(f)
    _add_params(f)
    f.set_defaults(func=cmd_fit)

    v = sub.add_parser(
        "sensitivity", help="dH_stop/dparam and elasticities along a curve", epilog=EXIT_CODES
    )
    v.add_argument("--theta", required=True, help="angles: START:STOP:STEP or V1,V2,... (deg)")
    v.add_argument("--out", default="sensitivity", help="output folder")
    _add_common(v)
    _add_params(v)
    v.set_defaults(func=cmd_sensitivity)

    r = sub.add_parser(
        "reproduce",
        help="the paper's figures at its parameters (about 1.5 minutes)",
        epilog=EXIT_CODES,
    )
    r.add_argument("--out", default="results", help="output folder")
    _add_common(r)
    r.set_defaults(func=cmd_reproduce)
    return p


def main(argv=None):
    """Run the command line; returns the exit code (0 done, 1 no answer, 2 bad input)."""
    global _QUIET
    parser = build_parser()
    args = parser.parse_args(argv)
    _QUIET = args.quiet
    try:
        _check_arguments(args, _setup())
        return args.func(args)
    except ValueError as e:
        sys.stderr.write(f"jaxchute: error: {e}\n")
        return 2
    except (_Failed, RuntimeError) as e:  # RuntimeError: a library call found no answer
        sys.stderr.write(f"jaxchute: error: {str(e).splitlines()[0]}\n")
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
