"""`print(fit_result)`: a fit report in the layout users know from lmfit's `fit_report`."""

import numpy as np

_BOUNDS = {"a": (0.0, np.inf), "b": (0.0, np.inf), "z0": (0.0, np.inf)}
_BOUNDS.update(beta=(1.0, np.inf), alpha0=(0.0, 1.0))


def _edge(name, x):
    if np.isnan(x):
        return "failed"
    if x in _BOUNDS[name]:
        return f"open ({x:g})"  # the profile never rose by 1 on this side
    return f"{x:.6g}"


def _statistics(res, lines):
    n, k = int(np.sum(np.isfinite(res.residuals))), len(res.free)
    unit = "deg" if res.residual == "theta" else "log H"
    from ._fit import _information  # noqa: PLC0415

    aic, bic = _information(res)
    dof = n - k
    lines += [
        "[[Fit Statistics]]",
        f"    # data points      = {n}",
        f"    # variables        = {k}",
        f"    chi-square         = {res.chi2:.6g}"
        + ("" if res.absolute_sigma else f" ({unit}^2: the data carry no uncertainties)"),
        f"    reduced chi-square = {res.chi2 / dof:.6g}"
        if dof > 0
        else "    reduced chi-square = -",
        f"    Akaike info crit   = {aic:.6g}",
        f"    Bayesian info crit = {bic:.6g}",
        f"    rms misfit         = {res.misfit_rms:.4g} {unit}",
        f"    converged          = {res.converged}: {res.message}",
        f"    steps              = {res.n_steps} ({res.n_repairs} fold repairs), "
        f"{res.wall_time:.1f} s ({res.compile_time:.1f} s to the first step)",
    ]
    if res.prior:
        lines.append(f"    prior chi-square   = {res.prior_chi2:.6g}")


def _variables(res, lines):
    lines.append("[[Variables]]")
    p = res.params
    for n in ("a", "b", "beta", "alpha0", "z0"):
        v = float(getattr(p, n))
        if n not in res.free:
            lines.append(f"    {n + ':':8s} {v:.6g} (fixed)")
            continue
        sd = res.stderr[n]
        rel = f" ({100 * sd / abs(v):.2f}%)" if v else ""
        text = f"    {n + ':':8s} {v:.6g} +/- {sd:.3g}{rel}"
        if n in res.intervals:
            lo, hi = res.intervals[n]
            text += f"  68% profile [{_edge(n, lo)}, {_edge(n, hi)}]"
        if n in res.prior:
            text += f"  prior {res.prior[n][0]:g} +/- {res.prior[n][1]:g}"
        lines.append(text)


def _correlations(res, lines, min_correl=0.1):
    pairs = []
    for i in range(len(res.free)):
        for j in range(i + 1, len(res.free)):
            c = float(res.correlation[i, j])
            if abs(c) >= min_correl:
                pairs.append((abs(c), f"    C({res.free[i]}, {res.free[j]}) = {c:+.4f}"))
    if pairs:
        lines.append(f"[[Correlations]] (unreported correlations are < {min_correl:.3f})")
        lines += [t for _, t in sorted(pairs, reverse=True)]


def _undetermined(res, lines):
    """The Gauss-Newton directions (relative parameters) along which the data leave more
    than 10 % (one standard error) of freedom, weakest first."""
    lam, V = np.asarray(res.gn_eigenvalues), np.asarray(res.gn_eigenvectors)
    n, k = int(np.sum(np.isfinite(res.residuals))), len(res.free)
    s2 = 1.0 if res.absolute_sigma else (res.chi2 / (n - k) if n > k else np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        spread = np.sqrt(s2 / lam)  # one standard error along each direction, relative
    weak = [i for i in range(lam.size) if not spread[i] <= 0.1]
    if not weak:
        return
    lines.append("[[Combinations the data hardly determine]] (one standard error, relative)")
    for i in weak:
        v = V[:, i] * np.sign(V[np.argmax(np.abs(V[:, i])), i])
        terms = " ".join(f"{c:+.2f} log {n}" for c, n in zip(v, res.free) if abs(c) >= 0.05)
        verdict = "  undetermined" if not spread[i] <= 1.0 else ""
        lines.append(f"    +/- {100 * spread[i]:.3g}% along {terms}{verdict}")


def _multistart(ms, lines):
    n, same = len(ms.loss), int(ms.same.sum())
    lines.append(
        f"[[Multi-start]] {n} starts in one batched program, {ms.wall_time:.1f} s: {same} "
        f"reached the best minimum (within 0.1 % in every parameter), "
        f"{int(ms.converged.sum())} converged"
    )
    for i in range(n):
        start = ", ".join(f"{v:.4g}" for v in ms.starts[i])
        end = ", ".join(f"{v:.4g}" for v in ms.ends[i])
        tag = "best" if i == ms.best else f"{100 * (np.exp(ms.distance[i]) - 1):.2g} % away"
        lines.append(
            f"    start {i}: ({start}) -> ({end}), loss {ms.loss[i]:.6g}"
            f"{'' if ms.converged[i] else ', not converged'} [{tag}]"
        )


def fit_report(res) -> str:
    lines = [f"[[Fit of {', '.join(res.free)} to {res.data.name}]] ({res.residual} residual)"]
    d = res.data.grain_diameter_mm
    if d is not None:  # the loader converted millimetres: say so
        size = f"{d[0]:g} mm" if np.all(d == d[0]) else f"{d.min():g}-{d.max():g} mm"
        lines.append(f"    H_stop converted from mm to grain diameters (d = {size})")
    _statistics(res, lines)
    _variables(res, lines)
    _correlations(res, lines)
    _undetermined(res, lines)
    if res.multistart is not None:
        _multistart(res.multistart, lines)
    lines.append("[[Thresholds of the fitted model]]")
    lines.append(
        f"    theta_inf = {res.theta_inf_deg:.4f} deg, theta_c = {res.theta_c_deg:.4f}"
        f" +/- {res.theta_c_error_deg:.1g} deg"
    )
    if np.any(res.unreachable):
        bad = ", ".join(f"{t:g}" for t in res.data.theta_deg[res.unreachable])
        lines.append(
            f"    data at theta = {bad} deg lie at or below theta_c: no layer matches them"
        )
    return "\n".join(lines)
