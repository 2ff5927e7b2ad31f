"""The `jaxchute` command line.

Every argument is checked before anything is compiled or written (`_check_arguments`): a
bad one gives a one-line error naming its flag and exit code 2, and no output folder.
Besides the public API it uses the package's own argument checks, so that the CLI and the
library accept exactly the same values."""

import argparse
import csv
import json
import os
import sys
import time

import numpy as np

FIG2_H = 40.0
FIG2_TEMPERATURE_ANGLES = (20.55, 20.90, 21.50, 22.50)
FIG2_DENSITY_ANGLES = (20.55, 20.90, 22.50, 24.50, 26.50)
A_V_NOTE = (
    "A_v is the coefficient of vmax = (2/3) A_v sqrt(sin theta) H**1.5 (velocities in units of "
    "k sqrt(g d), k = rho_c d^3/eta0). The paper calls it A_Bag and quotes A ~ 0.2; its two "
    "formulas cannot share one A_Bag (MODEL.md, correction 2), so this is the vmax-law "
    "coefficient, not the A_Bag of sigma = A_Bag gamma_dot**2."
)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 2
        sys.stderr.write(f"jaxchute: error: {message}\n")
        raise SystemExit(2)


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
    sys.stderr.write(f"[jaxchute] {msg}\n")
    sys.stderr.flush()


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
    g = p.add_argument_group("model parameters (paper defaults)")
    g.add_argument("--a", type=float, default=1.3)
    g.add_argument("--b", type=float, default=0.111)
    g.add_argument("--beta", type=float, default=1.5)
    g.add_argument("--alpha0", type=float, default=0.05)
    g.add_argument("--z0", type=float, default=0.5)
    g.add_argument("--k", type=float, default=1.0)
    g.add_argument("--momentum", choices=("consistent", "printed"), default="consistent")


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


def cmd_state(args):
    jc = _setup()
    from jaxchute import plot

    params = args.params
    t0 = time.perf_counter()
    states = jc.flowing_states(args.H, args.theta, params, throw=False)
    n = int(states.n_roots)
    print(
        f"H = {args.H:g}, theta = {args.theta:g} deg: {n} flowing-state root(s); "
        f"status: {jc.result_messages(states.result)[0]}"
    )
    head = ("tH", "t(0)", "phi(0)", "phi(H)", "vmax", "max Re lam")
    print(" ".join(f"{h:>{w}}" for h, w in zip(head, (12, 12, 9, 9, 12, 11))) + " stable")
    sol = jc.solve(args.H, args.theta, params, throw=False)
    thick = args.H > jc.Options().H_switch  # multiple shooting: the one root is sol's state
    for i in range(n):
        pr = sol if thick else jc.profiles(states.tH[i], args.H, args.theta, params)
        print(
            f"{float(states.tH[i]):12.6e} {float(pr.t[0]):12.6e} {float(pr.phi[0]):9.6f} "
            f"{float(pr.phi[-1]):9.6f} {float(pr.v[-1]):12.6e} "
            f"{float(states.max_eigenvalue[i]):11.4e} {'yes' if states.stable[i] else 'no'}"
        )
    print(
        "jammed (only t = 0 is stable)"
        if not sol.flowing
        else f"stable flowing state: tH = {float(sol.tH):.10g}, vmax = {float(sol.v[-1]):.10g}"
    )
    _progress(f"done in {time.perf_counter() - t0:.1f} s (including compilation)")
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
        print(f"wrote {stem}.csv and {stem}.png")
    return 0


def cmd_reproduce(args):
    jc = _setup()
    from jaxchute import plot

    os.makedirs(args.out, exist_ok=True)
    params = jc.Params()
    H = FIG2_H
    angles = sorted(set(FIG2_TEMPERATURE_ANGLES + FIG2_DENSITY_ANGLES))
    sols, summary = (
        {},
        {
            "H": H,
            "params": {
                k: float(getattr(params, k)) for k in ("a", "b", "beta", "alpha0", "z0", "k")
            },
            "A_v_note": A_V_NOTE,
            "states": [],
        },
    )
    t_start = time.perf_counter()
    for j, th in enumerate(angles):
        t0 = time.perf_counter()
        sol = jc.solve(H, th, params, throw=False)
        sols[th] = sol
        _progress(
            f"[{j + 1}/{len(angles)}] H = {H:g}, theta = {th:g} deg: "
            f"{'flowing' if sol.flowing else 'JAMMED'} ({time.perf_counter() - t0:.1f} s)"
        )
        st = sol.states
        n = int(st.n_roots)
        entry = {
            "theta_deg": th,
            "flowing": bool(sol.flowing),
            "status": str(sol.result),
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
        summary["states"].append(entry)
        cols = _profile_columns(sol)
        _write_csv(os.path.join(args.out, f"fig2_profile_theta{th:g}.csv"), cols)
    flowing = lambda ths: [(th, sols[th]) for th in ths if bool(sols[th].flowing)]  # noqa: E731
    plot.fig2_figure(
        flowing(FIG2_TEMPERATURE_ANGLES),
        flowing(FIG2_DENSITY_ANGLES),
        H,
        os.path.join(args.out, "fig2_profiles.png"),
    )
    plot.velocity_figure(flowing(angles), H, os.path.join(args.out, "velocity_bagnold.png"))
    summary.update(_reproduce_threshold(jc, plot, params, args.out))
    summary["wall_time_s"] = time.perf_counter() - t_start
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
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
            print(f"{e['theta_deg']:6.2f} jammed")
    print(
        f"theta_inf = {summary['theta_inf_deg']:.6f} deg, theta_c = "
        f"{summary['theta_c_deg']:.7f} +- {summary['theta_c_error_deg']:.1e} deg"
    )
    for th in (21.0, 22.0, 25.0, 30.0):
        i = summary["hstop_curve"]["theta_deg"].index(th)
        print(f"H_stop({th:g} deg) = {summary['hstop_curve']['H_stop'][i]:.8g}")
    print(
        f"wrote {args.out}/: fig1_hstop.png, fig2_profiles.png, velocity_bagnold.png, "
        "vmax_scaling.png, flow_rule.png, summary.json and CSVs"
    )
    return 0


def _parse_range(text, name, count=False):
    """'start:stop:step' (inclusive stop), or 'start:stop:count' with count=True."""
    from ._inputs import check_H, check_theta  # after _setup: jaxchute needs x64 first

    flag = f"argument --{name}"
    try:
        a, b, c = (float(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(
            f"{flag} must be start:stop:{'count' if count else 'step'}, got {text!r}"
        ) from None
    if not np.all(np.isfinite((a, b, c))):
        raise ValueError(f"{flag} must be finite, got {text!r}")
    if count:
        if c < 1 or c != int(c):
            raise ValueError(f"{flag}: count must be a positive integer, got {c:g}")
        values = np.linspace(a, b, int(c))
        check_H(values, flag)
        return values
    if c <= 0 or b < a:
        raise ValueError(f"{flag}: need start <= stop and step > 0, got {text!r}")
    values = np.round(np.arange(a, b + 0.5 * c, c), 10)
    check_theta(values, flag)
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
        args.thetas = _parse_range(args.theta, "theta")
    if args.command == "phase-diagram" and args.H:
        args.Hs = _parse_range(args.H, "H", count=True)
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
    status = jc.result_messages(curve.result)
    _write_csv(
        os.path.join(out_dir, stem + ".csv"),
        {"theta_deg": thetas, "H_stop": curve.H_stop, "tH": curve.tH},
    )
    with open(os.path.join(out_dir, stem + "_status.txt"), "w") as f:
        for th, st in zip(thetas, status):
            f.write(f"{th:g}\t{st}\n")
    plot.hstop_figure(
        thetas, curve.H_stop, t_inf, float(lim.theta_c_deg), os.path.join(out_dir, stem + ".png")
    )
    return curve, lim, t_inf, t_curve


def _reproduce_threshold(jc, plot, params, out_dir):
    thetas = _parse_range("20.2:30:0.2", "theta")
    curve, lim, t_inf, t_curve = _threshold_outputs(
        jc, plot, params, thetas, out_dir, "fig1_hstop"
    )
    H_stop = dict(zip(np.round(thetas, 6), np.asarray(curve.H_stop)))
    vmax_rows, rule_rows, rows_json = [], [], []
    angles = (22.0, 24.0, 26.0, 28.0)
    for j, th in enumerate(angles):
        hs = float(H_stop[np.round(th, 6)])
        Hs = np.geomspace(1.5 * hs, 60.0, 8)
        _progress(
            f"[{j + 1}/{len(angles)}] velocity scaling at theta = {th:g} deg (H_stop = {hs:.3f})"
        )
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
    plot.flow_rule_figure(rule_rows, os.path.join(out_dir, "flow_rule.png"))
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
            "n_finite": int(fin.sum()),
            "wall_time_s": t_curve,
        },
        "velocity_scaling": rows_json,
    }


def cmd_phase_diagram(args):
    jc = _setup()
    from jaxchute import plot

    params, thetas = args.params, args.thetas
    os.makedirs(args.out, exist_ok=True)
    curve, lim, t_inf, _ = _threshold_outputs(jc, plot, params, thetas, args.out, "hstop")
    print(
        f"theta_inf = {t_inf:.6f} deg (bulk bound); theta_c = {float(lim.theta_c_deg):.7f} "
        f"+- {float(lim.error_deg):.1e} deg (thick-layer limit: theta_stop at H = 1000)"
    )
    for th, h in zip(thetas, np.asarray(curve.H_stop)):
        print(f"  theta = {th:7.3f} deg   H_stop = {h:.8g}")
    if args.H:
        Hs = args.Hs
        HH, TT = np.meshgrid(Hs, thetas, indexing="ij")
        _progress(f"phase diagram: {HH.size} points")
        pd = jc.phase_diagram(HH, TT, params, progress=True)
        _write_csv(
            os.path.join(args.out, "phase_diagram.csv"),
            {
                "H": HH.ravel(),
                "theta_deg": TT.ravel(),
                "flowing": np.asarray(pd.flowing).ravel().astype(float),
                "tH": np.asarray(pd.tH).ravel(),
                "n_roots": np.asarray(pd.n_roots).ravel().astype(float),
            },
        )
        plot.phase_map_figure(
            Hs, thetas, pd.n_roots, pd.flowing, os.path.join(args.out, "phase_diagram.png")
        )
    print(f"wrote {args.out}/hstop.csv, hstop.png" + (" and phase_diagram.*" if args.H else ""))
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
    os.makedirs(out_dir, exist_ok=True)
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
        progress=True,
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
    with open(os.path.join(out_dir, "fit.json"), "w") as f:
        json.dump(summary, f, indent=2)
    _write_csv(
        os.path.join(out_dir, "fit_curve.csv"),
        {"theta_deg": thetas, "H_stop_fit": curve, "H_stop_start": start},
    )
    plot.fit_figure(res, thetas, curve, start, os.path.join(out_dir, "fit.png"))
    plot.loss_figure(res.loss_history, os.path.join(out_dir, "loss.png"), res)
    _sensitivity_outputs(
        jc, plot, res.params, thetas, out_dir, f"sensitivity at the fit to {stem}", free
    )
    print(res)
    print(f"wrote {out_dir}/fit.json, fit.png, loss.png, sensitivity.png")
    return 0 if res.converged else 1


def _values(params):
    return {n: float(getattr(params, n)) for n in ("a", "b", "beta", "alpha0", "z0", "k")}


def cmd_sensitivity(args):
    jc = _setup()
    from jaxchute import plot

    params, thetas = args.params, args.thetas
    os.makedirs(args.out, exist_ok=True)
    _progress(f"H_stop and its derivatives at {len(thetas)} angles...")
    sens = _sensitivity_outputs(jc, plot, params, thetas, args.out, "sensitivity of H_stop")
    for i, th in enumerate(thetas):
        es = "  ".join(f"{n} {sens.elasticity[n][i]:+.3f}" for n in sens.elasticity)
        print(f"  theta = {th:7.3f}  H_stop = {float(sens.H_stop[i]):.6g}  elasticities: {es}")
    print(f"wrote {args.out}/sensitivity.csv, sensitivity.png")
    return 0


def cmd_bench(args):
    try:
        import scipy  # noqa: F401
    except ImportError:
        raise ValueError(
            "`jaxchute bench` compares against scipy, which is not installed: "
            "pip install 'jaxchute[bench]'"
        ) from None
    import jax

    jax.config.update("jax_enable_x64", True)  # before jaxchute creates any array
    from . import _bench

    tasks = tuple(t for t in args.tasks.split(",") if t) if args.tasks else _bench.TASKS
    for t in tasks:
        if t not in _bench.TASKS:
            raise ValueError(f"unknown task {t!r} in --tasks; expected some of {_bench.TASKS}")
    jc = _setup()
    _bench.run_bench(jc, args.out, quick=args.quick, tasks=tasks, do_scaling=not args.no_scaling)
    return 0


def build_parser():
    p = _Parser(
        prog="jaxchute",
        description="Granular chute flow: the Bocquet-Errami-"
        "Lubensky kinetic-hydrodynamic model (PRL 89, 184301, 2002).",
    )
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("state", help="every flowing state at one (H, theta)")
    s.add_argument("--H", type=float, required=True, help="thickness in grain diameters")
    s.add_argument("--theta", type=float, required=True, help="inclination in degrees")
    s.add_argument("--out", help="directory for the stable state's CSV and PNG")
    _add_params(s)
    s.set_defaults(func=cmd_state)
    d = sub.add_parser("phase-diagram", help="H_stop(theta) and an (H, theta) map")
    d.add_argument("--theta", required=True, help="angles start:stop:step in degrees")
    d.add_argument("--H", help="thicknesses start:stop:count for the (H, theta) map")
    d.add_argument("--out", default="phase", help="output directory (default: phase)")
    _add_params(d)
    d.set_defaults(func=cmd_phase_diagram)
    f = sub.add_parser("fit", help="fit parameters to an H_stop(theta) CSV")
    f.add_argument("data", help="CSV with columns theta_deg,H_stop[,sigma_theta_deg,sigma_H]")
    f.add_argument(
        "--free",
        default="b,z0",
        help="parameters to fit, among a,b,beta,alpha0,z0 (default b,z0: what H_stop data"
        " determine; the report says whether more are)",
    )
    f.add_argument("--residual", choices=("theta", "H"), default="theta")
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
        help="grain diameter for a file whose thicknesses are in mm (column H_stop_mm), if the"
        " file does not give it (a line '# grain_diameter_mm: 0.5' or a column)",
    )
    f.add_argument("--max-steps", type=int, default=300)
    f.add_argument("--out", help="output directory (default: fit_<data file stem>)")
    _add_params(f)
    f.set_defaults(func=cmd_fit)
    v = sub.add_parser("sensitivity", help="dH_stop/dparam and elasticities along a curve")
    v.add_argument("--theta", required=True, help="angles start:stop:step in degrees")
    v.add_argument("--out", default="sensitivity", help="output directory")
    _add_params(v)
    v.set_defaults(func=cmd_sensitivity)
    r = sub.add_parser("reproduce", help="the paper's figures at its parameters")
    r.add_argument("--out", default="results", help="output directory (default: results)")
    r.set_defaults(func=cmd_reproduce)
    b = sub.add_parser("bench", help="work-precision, scipy baseline, scaling, compile times")
    b.add_argument("--quick", action="store_true", help="a reduced run (under five minutes)")
    b.add_argument("--out", default="bench", help="output directory (default: bench)")
    b.add_argument("--tasks", help="comma-separated subset of the tasks (default: all)")
    b.add_argument("--no-scaling", action="store_true", help="skip the scaling measurements")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command != "bench":  # bench checks its own flags before jax is set up
            _check_arguments(args, _setup())
        return args.func(args)
    except ValueError as e:
        sys.stderr.write(f"jaxchute: error: {e}\n")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
