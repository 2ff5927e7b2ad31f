"""Calibration: the CSV loader, synthetic parameter recovery, gradients, sensitivities; and
what a fit says about its uncertainty: profile-likelihood intervals checked against chi2
recomputed from scratch by `theta_stop`, Gaussian priors against their closed form, the
report, the convergence tests, and a fit that cannot converge saying why. (One file: every
fit of 10 points shares the compiled step of the first, whatever its free parameters.)"""

import contextlib
import dataclasses
import io
import json
import os
import re
import tempfile

import jax
import jax.numpy as jnp
import numpy as np
import oracle
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxchute as jc
from jaxchute import _fit, _profile
from jaxchute import _laws as laws
from jaxchute._fit import _Tolerances
from jaxchute._options import Options

DATA = os.path.join(os.path.dirname(__file__), "data")
FITS = os.path.join(os.path.dirname(__file__), "..", "fits")
TRUTH = jc.Params(a=1.5, b=0.09, beta=1.8, alpha0=0.05, z0=0.8)  # as fits/make_datasets.py
FREE = ("a", "b", "beta", "z0")


@pytest.mark.parametrize(
    "name, message",
    [
        ("missing_column.csv", r"missing_column\.csv, line 1: missing column 'H_stop'"),
        ("non_numeric.csv", r"non_numeric\.csv, line 3: H_stop = 'abc' is not a number"),
        ("empty_cell.csv", r"empty_cell\.csv, line 3: H_stop = '' is not a number"),
        ("angle_out_of_range.csv", r"line 3: theta_deg = 95\.0 is outside \(0, 90\)"),
        ("negative_H.csv", r"negative_H\.csv, line 3: H_stop = -1\.0 must be > 0"),
        ("duplicate_row.csv", r"line 4: duplicate row .* first at line 2"),
        ("no_rows.csv", r"no_rows\.csv: no data rows"),
        ("unknown_column.csv", r"line 1: unknown column 'weight'"),
        ("short_row.csv", r"short_row\.csv, line 3: 1 cells, expected 2"),
        ("zero_sigma.csv", r"line 3: sigma_theta_deg = 0\.0 must be > 0"),
        ("does_not_exist.csv", r"does_not_exist\.csv: cannot read"),
        ("no_header.csv", r"no_header\.csv: no header line"),
        ("repeated_column.csv", r"repeated_column\.csv, line 1: repeated column"),
        ("nan_angle.csv", r"nan_angle\.csv, line 3: theta_deg = nan is not a finite number"),
        ("inf_H.csv", r"inf_H\.csv, line 3: H_stop = inf is not a finite number"),
        ("nan_sigma.csv", r"nan_sigma\.csv, line 3: sigma_H = nan is not a finite number"),
    ],
)
def test_malformed_files_raise_their_error(name, message):
    with pytest.raises(ValueError, match=message):
        jc.load_hstop_csv(os.path.join(DATA, name))


def test_valid_file_loads_every_row():
    d = jc.load_hstop_csv(os.path.join(DATA, "valid.csv"))
    np.testing.assert_array_equal(d.theta_deg, [22.0, 25.0])
    np.testing.assert_array_equal(d.H_stop, [10.5, 4.1])
    np.testing.assert_array_equal(d.sigma_H, [0.5, 0.2])
    assert d.sigma_theta_deg is None


@settings(max_examples=50, deadline=None)
@given(
    rows=st.lists(
        st.tuples(
            st.floats(1e-6, 90.0, exclude_max=True, exclude_min=True),
            st.floats(1e-6, 1e6),
            st.floats(1e-6, 10.0),
        ),
        min_size=1,
        max_size=12,
        unique_by=lambda r: (r[0], r[1]),
    ),
    with_sigma=st.booleans(),
    comment=st.booleans(),
)
def test_any_valid_file_loads_exactly(rows, with_sigma, comment):
    """Every valid row comes back bit for bit (repr round-trips floats), in file order,
    whatever the comments, blank lines and column order."""
    header = ["H_stop", "theta_deg"] + (["sigma_theta_deg"] if with_sigma else [])
    lines = (["# digitised by hand", ""] if comment else []) + [",".join(header)]
    for theta, H, s in rows:
        cells = [repr(H), repr(theta)] + ([repr(s)] if with_sigma else [])
        lines += [",".join(cells)] + (["# a comment between rows"] if comment else [])
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "data.csv")
        with open(path, "w") as f:
            f.write("\n".join(lines) + "\n")
        data = jc.load_hstop_csv(path)
    np.testing.assert_array_equal(data.theta_deg, [r[0] for r in rows])
    np.testing.assert_array_equal(data.H_stop, [r[1] for r in rows])
    if with_sigma:
        np.testing.assert_array_equal(data.sigma_theta_deg, [r[2] for r in rows])
    else:
        assert data.sigma_theta_deg is None
    assert data.sigma_H is None


def test_shipped_datasets_load():
    for name in ("forterre_pouliquen_2003_glass", "pouliquen_forterre_2002_glass"):
        d = jc.load_hstop_csv(os.path.join(FITS, name + ".csv"))
        assert len(d) >= 10 and np.all(np.diff(d.theta_deg) != 0)
    # the sampled published law, recomputed here
    d = jc.load_hstop_csv(os.path.join(FITS, "forterre_pouliquen_2003_glass.csv"))
    t, z1, z2 = (
        np.tan(np.deg2rad(d.theta_deg)),
        np.tan(np.deg2rad(20.9)),
        np.tan(np.deg2rad(32.76)),
    )
    np.testing.assert_allclose(d.H_stop, 1.65 * (z2 - t) / (t - z1), rtol=1e-9)
    # the 2002 law, tan theta_stop = tan d1 + (tan d2 - tan d1) / (1 + H / 1.3), written
    # again here; and the package's two forms of it (theta_stop(H), H_stop(theta)) invert
    # each other on the file's points
    d = jc.load_hstop_csv(os.path.join(FITS, "pouliquen_forterre_2002_glass.csv"))
    d1, d2 = np.tan(np.deg2rad(21.0)), np.tan(np.deg2rad(30.7))
    law = np.rad2deg(np.arctan(d1 + (d2 - d1) / (1.0 + d.H_stop / 1.3)))
    np.testing.assert_allclose(d.theta_deg, law, rtol=1e-9)
    np.testing.assert_allclose(laws.theta_stop_pouliquen_forterre_2002(d.H_stop), law, rtol=1e-12)
    np.testing.assert_allclose(laws.hstop_pouliquen_forterre_2002(law), d.H_stop, rtol=1e-9)


def test_bad_fit_arguments():
    d = jc.HstopData([22.0, 25.0], [10.0, 4.0])
    with pytest.raises(ValueError, match="'k', which cannot be fitted"):
        jc.fit(d, free=("a", "k"))
    with pytest.raises(ValueError, match="repeats a name"):
        jc.fit(d, free=("a", "a"))
    with pytest.raises(ValueError, match="`residual` must be 'theta' or 'H', got 'h'"):
        jc.fit(d, residual="h")
    with pytest.raises(ValueError, match="Params.beta = 1.0 is at its bound"):
        jc.fit(d, jc.Params(beta=1.0), free=("beta", "z0"))
    with pytest.raises(ValueError, match="H_stop = 0.0 must be > 0"):
        jc.HstopData([22.0], [0.0])
    with pytest.raises(ValueError, match="`starts` = 1 must be >= 2"):
        jc.fit(d, starts=1)
    with pytest.raises(ValueError, match="`start_factor` = 1.0 must be > 1"):
        jc.fit(d, starts=3, start_factor=1.0)
    with pytest.raises(ValueError, match="`starts` is empty"):
        jc.fit(d, starts=[])


@pytest.fixture(scope="session")
def synthetic_exact():
    """Noise-free theta_stop at TRUTH, at the H of the shipped synthetic dataset, made by
    the independent oracle from scratch (0.1-0.4 s a point)."""
    H = jc.load_hstop_csv(os.path.join(FITS, "synthetic_jaxchute.csv")).H_stop
    par = {n: float(getattr(TRUTH, n)) for n in ("a", "b", "beta", "alpha0", "z0")}
    theta = np.array([np.rad2deg(oracle.theta_stop(float(h), par)[1]) for h in H])
    assert np.all(np.isfinite(theta))
    return jc.HstopData(theta, H, name="exact (oracle)")


@pytest.fixture(scope="session")
def exact_fit(synthetic_exact):
    """From 10 % off the truth in every free parameter (from the paper's parameters, 48
    steps instead of 35, to 3e-10: the slow noisy fit starts there)."""
    start = jc.Params(a=1.35, b=0.099, beta=1.65, alpha0=0.05, z0=0.72)
    return jc.fit(synthetic_exact, start, FREE)


def test_synthetic_recovery_noise_free(exact_fit):
    r = exact_fit
    assert r.converged, r.message
    for n in FREE:
        np.testing.assert_allclose(
            float(getattr(r.params, n)), float(getattr(TRUTH, n)), rtol=1e-4
        )
    assert r.misfit_rms < 1e-6
    # frozen parameters did not move at all
    assert float(r.params.alpha0) == 0.05 and float(r.params.k) == 1.0
    assert r.params.momentum == "consistent"
    assert not r.unreachable.any() and r.theta_c_deg > r.theta_inf_deg
    # the fit's theta_c starts its chain from the fit's own fold at fold_H_switch
    # (`_fit._theta_c`), theta_c from theta_stop's: the same limit
    lim = jc.theta_c(r.params)
    np.testing.assert_allclose(r.theta_c_deg, float(lim.theta_c_deg), rtol=1e-11)
    np.testing.assert_allclose(r.theta_c_error_deg, float(lim.error_deg), rtol=1e-3, atol=1e-12)
    # the Gauss-Newton matrix is positive definite, and its eigen-directions (in relative
    # parameters) and the errors describe one matrix: cov is proportional to
    # diag(p) (J_rel^T J_rel)^-1 diag(p); a mismatch of scaling or of parameter order fails
    assert np.all(r.gn_eigenvalues > 0)
    p = np.array([float(getattr(r.params, n)) for n in FREE])
    V, lam = r.gn_eigenvectors, r.gn_eigenvalues
    M = (p[:, None] * V / lam) @ (V.T * p[None, :])
    d = np.sqrt(np.diag(M))
    np.testing.assert_allclose(r.correlation, M / np.outer(d, d), rtol=0, atol=1e-6)
    sd = np.array([r.stderr[n] for n in FREE])
    np.testing.assert_allclose(sd / sd[0], d / d[0], rtol=1e-6)


@pytest.mark.slow  # a second full fit: ~2 minutes
def test_noisy_fit_truth_within_three_standard_errors(exact_fit):
    r = jc.fit(os.path.join(FITS, "synthetic_jaxchute.csv"), jc.Params(), FREE)
    assert r.converged, r.message
    for n in FREE:
        err = abs(float(getattr(r.params, n)) - float(getattr(TRUTH, n)))
        assert err < 3 * r.stderr[n], (n, err, r.stderr[n])
    # chi2 per degree of freedom of a correct noise model is about 1
    assert 0.05 < r.chi2 / (len(r.data) - 4) < 4.0


def test_loss_gradient_matches_finite_differences(synthetic_exact):
    """The step's gradient 2 J^T r / n (forward-mode IFT) against central differences."""
    d = synthetic_exact
    base = jc.Params()
    opt = _fit._wrapped(None)
    fixed, target = jnp.asarray(d.H_stop), jnp.asarray(d.theta_deg)
    ones = jnp.ones(len(d))
    us, ok = _fit._solve_all(fixed, base, Options(), "theta")
    free = jnp.asarray([float(n in FREE) for n in _fit.FITTABLE])  # alpha0 is not
    z = jnp.stack([_fit._TRANSFORMS[n][0](getattr(base, n)) for n in _fit.FITTABLE])
    state = _fit._strong(opt.init(z))
    no_prior = jnp.zeros((2, 5))
    arrays = (fixed, target, ones, ones, base, no_prior, free, 1.0 - free)

    def at(z):
        return _fit._step((z, state, us, *arrays), (opt, Options(), "theta"))

    out = at(z)
    grad = np.asarray(2.0 * out[7].T @ out[6] / len(d))
    assert grad[_fit.FITTABLE.index("alpha0")] == 0.0  # not free: its column is zero
    h = 1e-5
    for i in (_fit.FITTABLE.index(n) for n in FREE):
        e = jnp.zeros(5).at[i].set(h)
        fd = (float(at(z + e)[3]) - float(at(z - e)[3])) / (2 * h)
        np.testing.assert_allclose(grad[i], fd, rtol=1e-5, atol=1e-8 * np.abs(grad).max())


def test_sensitivity_matches_finite_differences(paper):
    # four angles: the hstop_curve program of test_threshold (compiled once per run)
    th = np.array([22.0, 25.0, 28.0, 30.0])
    s = jc.sensitivity(th, paper)
    H = np.asarray(s.H_stop)
    for name in ("b", "z0"):
        v = float(getattr(paper, name))
        h = 1e-5 * v
        plus = jc.hstop_curve(th, jc.Params(**{**_values(paper), name: v + h}))
        minus = jc.hstop_curve(th, jc.Params(**{**_values(paper), name: v - h}))
        fd = (np.asarray(plus) - np.asarray(minus)) / (2 * h)
        np.testing.assert_allclose(s.derivative[name], fd, rtol=1e-5)
        np.testing.assert_allclose(s.elasticity[name], v * fd / H, rtol=1e-5)
    assert np.all(s.derivative["theta_deg"] < 0)


def _values(p):
    return {n: float(getattr(p, n)) for n in ("a", "b", "beta", "alpha0", "z0", "k")}


@pytest.mark.slow
def test_synthetic_recovery_with_thickness_residual(synthetic_exact):
    """The H residual (log H_stop(theta_i) - log H_i) recovers the truth too (slow: it
    compiles the fold solve in (tH, H) at fixed angle; run with `pytest -m slow`)."""
    r = jc.fit(synthetic_exact, jc.Params(), FREE, residual="H")
    assert r.converged, r.message
    for n in FREE:
        np.testing.assert_allclose(
            float(getattr(r.params, n)), float(getattr(TRUTH, n)), rtol=1e-3
        )
    np.testing.assert_allclose(r.model, synthetic_exact.H_stop, rtol=1e-6)


@pytest.mark.slow  # a fit step program of its own (the optimiser's update is in it)
def test_fit_with_an_optax_optimiser(synthetic_exact):
    """optax's L-BFGS through the same jitted step (value, gradient and line search on the
    tracked folds) recovers two parameters from noise-free data."""
    import optax

    start = jc.Params(a=1.3, b=0.09, beta=1.8, alpha0=0.05, z0=0.6)
    res = jc.fit(synthetic_exact, start, ("a", "z0"), optimizer=optax.lbfgs(), max_steps=200)
    assert res.converged, res.message
    np.testing.assert_allclose(float(res.params.a), 1.5, rtol=1e-4)
    np.testing.assert_allclose(float(res.params.z0), 0.8, rtol=1e-4)
    assert float(res.params.b) == 0.09 and float(res.params.beta) == 1.8  # frozen


# ---- uncertainty: intervals, priors, the report, convergence ----

NOISY = os.path.join(FITS, "synthetic_jaxchute.csv")  # sigma_theta_deg = 0.02 deg
TRUTH_VALUES = dict(a=1.5, b=0.09, beta=1.8, alpha0=0.05, z0=0.8)
START = jc.Params(**{**TRUTH_VALUES, "z0": 0.7})


def _chi2(data, params):
    """chi2 from scratch: theta_stop at every data point (no tracking, no fit code)."""
    model = np.array([float(jc.theta_stop(float(H), params)) for H in data.H_stop])
    return float(np.sum(((model - data.theta_deg) / data.sigma_theta_deg) ** 2))


class _NoLimit:
    """theta_c, which every fit computes at its end (three multiple-shooting thicknesses,
    seconds), stubbed where a test is about something else (it is tested with the fits
    above and in test_thick_layers)."""

    theta_c_deg = error_deg = float("nan")


def _without_theta_c(monkeypatch):
    monkeypatch.setattr(_fit, "_theta_c", lambda *a, **k: _NoLimit())


@pytest.fixture(scope="module")
def z0_fit_and_log():
    """The fit of z0 alone with its profile, and what its progress bars wrote."""
    with pytest.MonkeyPatch.context() as m, contextlib.redirect_stderr(io.StringIO()) as err:
        _without_theta_c(m)
        r = jc.fit(NOISY, START, ("z0",), intervals=True, progress=True)
    return r, err.getvalue()


@pytest.fixture(scope="module")
def z0_fit(z0_fit_and_log):
    return z0_fit_and_log[0]


def test_progress_counts_the_steps_and_every_profile_refit(z0_fit_and_log):
    r, log = z0_fit_and_log
    assert re.search(rf"\[jaxchute fit\]:.*{r.n_steps}/300", log), log
    # one tick per refit: every point of the profile but its minimum
    n_refits = len(r.profiles["z0"][0]) - 1
    assert re.search(rf"\[jaxchute profiles\]: {n_refits} refits .*z0\]", log), log


def test_profile_interval_is_where_chi2_rises_by_one(z0_fit):
    """One free parameter: its profile is chi2 itself, so each edge of the 68 % interval is
    where chi2, recomputed from scratch, is chi2_min + 1 (the data carry sigma)."""
    r = z0_fit
    assert r.converged and r.absolute_sigma, r.message
    lo, hi = r.intervals["z0"]
    z0 = float(r.params.z0)
    assert lo < z0 < hi
    data = jc.load_hstop_csv(NOISY)
    chi2_min = _chi2(data, r.params)
    np.testing.assert_allclose(chi2_min, r.chi2, rtol=1e-6)
    for edge in (lo, hi):
        rise = _chi2(data, jc.Params(**{**TRUTH_VALUES, "z0": edge})) - chi2_min
        assert abs(rise - 1.0) < 2e-3, (edge, rise)
    # chi2 is nearly quadratic in z0 here: the interval is +- one Gauss-Newton error
    np.testing.assert_allclose([z0 - lo, hi - z0], r.stderr["z0"], rtol=0.05)
    # the profile's points: ascending, the minimum among them, a point at each edge
    values, rise = r.profiles["z0"]
    assert np.all(np.diff(values) > 0) and rise[values == z0] == 0.0 and np.all(rise >= 0)
    for edge in (lo, hi):
        assert abs(rise[np.argmin(np.abs(values - edge))] - 1.0) < 1e-2
    # and, nearly quadratic, the parabola of the error within the interval
    inside = (values > lo) & (values < hi)
    np.testing.assert_allclose(
        rise[inside], ((values[inside] - z0) / r.stderr["z0"]) ** 2, atol=0.05
    )


def test_profile_figure_draws_every_free_parameter(z0_fit, tmp_path):
    from jaxchute import plot

    plot.profile_figure(z0_fit, tmp_path / "profiles.png")
    assert (tmp_path / "profiles.png").stat().st_size > 10_000


def test_a_prior_combines_with_the_data_as_gaussians(z0_fit, monkeypatch):
    """A Gaussian prior on a parameter the data fix nearly linearly: the answer and its
    error are the inverse-variance combination of the data's and the prior's."""
    _without_theta_c(monkeypatch)
    mean, sigma = 0.78, 0.005
    r = jc.fit(NOISY, START, ("z0",), prior={"z0": (mean, sigma)})
    z_d, s_d = float(z0_fit.params.z0), z0_fit.stderr["z0"]
    w_d, w_p = s_d**-2, sigma**-2
    expected = (w_d * z_d + w_p * mean) / (w_d + w_p)
    assert abs(float(r.params.z0) - expected) < 0.05 * (w_d + w_p) ** -0.5
    np.testing.assert_allclose(r.stderr["z0"], (w_d + w_p) ** -0.5, rtol=0.02)
    np.testing.assert_allclose(r.prior_chi2, ((float(r.params.z0) - mean) / sigma) ** 2)
    assert r.prior == {"z0": (mean, sigma)}


def test_report_and_json(z0_fit):
    text = str(z0_fit)
    for part in ("[[Fit Statistics]]", "[[Variables]]", "reduced chi-square", "68% profile"):
        assert part in text
    assert "a:       1.5 (fixed)" in text
    summary = json.loads(json.dumps(z0_fit.to_dict(), allow_nan=False))
    assert summary["intervals"]["z0"] == list(z0_fit.intervals["z0"])
    assert np.isfinite(summary["aic"]) and summary["absolute_sigma"] is True


def test_report_says_what_the_data_leave_open(z0_fit):
    """The report's lines for what a fit leaves open, on the z0 fit with its fields
    replaced (no computation): a profile side open at the domain's edge and one whose
    refit failed, a prior, a direction the data hardly determine (Gauss-Newton eigenvalue
    1e-4 with the data's own sigma: one standard error is 100 times the parameter), the
    conversion from millimetres, and a point below theta_c."""
    n = len(z0_fit.data.theta_deg)
    unreachable = np.arange(n) == 0
    res = dataclasses.replace(
        z0_fit,
        data=dataclasses.replace(z0_fit.data, grain_diameter_mm=np.full(n, 0.5)),
        intervals={"z0": (0.0, np.nan)},
        prior={"z0": (0.8, 0.01)},
        prior_chi2=0.25,
        gn_eigenvalues=np.array([1e-4]),
        unreachable=unreachable,
    )
    lines = str(res).splitlines()
    z0_line = next(t for t in lines if t.strip().startswith("z0:"))
    assert z0_line.endswith("68% profile [open (0), failed]  prior 0.8 +/- 0.01"), z0_line
    assert "    prior chi-square   = 0.25" in lines
    assert "    H_stop converted from mm to grain diameters (d = 0.5 mm)" in lines
    weak = lines.index("[[Combinations the data hardly determine]] (one standard error, relative)")
    assert lines[weak + 1] == "    +/- 1e+04% along +1.00 log z0  undetermined"
    theta = f"{z0_fit.data.theta_deg[0]:g}"
    assert (
        f"    data at theta = {theta} deg lie at or below theta_c: no layer matches them" in lines
    )


@pytest.mark.parametrize(
    "prior, message",
    [
        ({"a": (1.0, 0.1)}, r"`prior` names 'a', which is not free"),
        ({"z0": (1.0, 0.0)}, r"sigma = 0.0 must be finite, > 0"),
        ({"z0": 1.0}, r"`prior` of 'z0' must be \(mean, sigma\)"),
    ],
)
def test_bad_priors_are_refused_before_any_computation(prior, message):
    with pytest.raises(ValueError, match=message):
        jc.fit(NOISY, START, ("z0",), prior=prior)


@pytest.mark.parametrize(
    "profile, open_below",
    [
        (lambda dz: (dz / 0.3) ** 2, False),  # quadratic: +- one error
        (lambda dz: (dz / 0.3) ** 2 * (1 + dz), False),  # skewed
        (lambda dz: 1e-3 * dz**2 if dz < 0 else (dz / 0.3) ** 2, True),  # flat below
    ],
)
def test_edges_of_known_profiles(monkeypatch, profile, open_below):
    """The edge search (doubling from one error, then regula falsi on sqrt(delta chi2))
    on profiles given in closed form, against brentq; an edge beyond e^5 is open."""
    from scipy.optimize import brentq

    class Best:
        z = np.zeros(1)

    monkeypatch.setattr(_profile, "_refit", lambda problem, warm, k, z, tol: (profile(z), warm))
    tol = _Tolerances(1e-8, 1e-10, 1e-10)
    for sign in (-1.0, 1.0):
        seen = []
        got = _profile._edge(None, Best(), 0, sign, 0.2, 0.0, 1.0, tol, seen)
        # every refit is a point of the profile, on the side searched
        assert seen and all(np.sign(x) == sign and c == profile(x) for x, c, _ in seen)
        if open_below and sign < 0:
            assert got == -np.inf
            continue
        want = brentq(lambda x: profile(x) - 1.0, 0.0, sign * 0.5)
        np.testing.assert_allclose(got, want, atol=1e-3)


def test_a_fit_that_cannot_converge_says_why(monkeypatch):
    """Stopped by max_steps, a fit names the combination still moving (the weakest
    Gauss-Newton direction) and what to do about it: here z0 is well determined (a 1 %
    standard error), so more steps."""
    _without_theta_c(monkeypatch)
    r = jc.fit(NOISY, START, ("z0",), max_steps=1)
    assert not r.converged
    assert "max_steps = 1 reached; still moving along (+1.00 log z0" in r.message
    assert r.message.endswith(": raise max_steps")


# ---- H_stop in millimetres ----


def _csv(tmp_path, text, name="mm.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_millimetres_are_divided_by_the_grain_diameter(tmp_path):
    """From a header line, a column (several bead sizes) or the argument; sigma_H too."""
    line = "# grain_diameter_mm: 0.5\ntheta_deg,H_stop_mm,sigma_H_mm\n22,5.0,0.25\n25,2.0,0.1\n"
    d = jc.load_hstop_csv(_csv(tmp_path, line))
    np.testing.assert_array_equal(d.H_stop, [10.0, 4.0])
    np.testing.assert_array_equal(d.sigma_H, [0.5, 0.2])
    np.testing.assert_array_equal(d.grain_diameter_mm, [0.5, 0.5])
    column = "theta_deg,H_stop_mm,grain_diameter_mm\n22,5.0,0.5\n25,2.0,0.25\n"
    np.testing.assert_array_equal(jc.load_hstop_csv(_csv(tmp_path, column)).H_stop, [10.0, 8.0])
    bare = "theta_deg,H_stop_mm\n22,5.0\n"
    d = jc.load_hstop_csv(_csv(tmp_path, bare), grain_diameter_mm=0.25)
    np.testing.assert_array_equal(d.H_stop, [20.0])
    assert jc.load_hstop_csv(os.path.join(DATA, "valid.csv")).grain_diameter_mm is None


@pytest.mark.parametrize(
    "text, kwargs, message",
    [
        ("theta_deg,H_stop_mm\n22,5\n", {}, r"mm\.csv: H_stop_mm needs the grain diameter"),
        (
            "# grain_diameter_mm: 0.5\ntheta_deg,H_stop_mm\n22,5\n",
            {"grain_diameter_mm": 0.5},
            r"mm\.csv: the grain diameter is given 2 times \(the argument",
        ),
        (
            "# grain_diameter_mm: -1\ntheta_deg,H_stop_mm\n22,5\n",
            {},
            r"line 1: grain_diameter_mm = -1\.0 must be > 0",
        ),
        (
            "# grain_diameter_mm: x\ntheta_deg,H_stop_mm\n22,5\n",
            {},
            r"line 1: grain_diameter_mm = 'x' is not",
        ),
        (
            "theta_deg,H_stop_mm,grain_diameter_mm\n22,5,0.5\n25,2,0\n",
            {},
            r"line 3: grain_diameter_mm = 0\.0",
        ),
        ("theta_deg,H_stop,H_stop_mm\n22,5,1\n", {}, r"line 1: both H_stop .* and H_stop_mm"),
        (
            "theta_deg,H_stop_mm,sigma_H\n22,5,1\n",
            {"grain_diameter_mm": 1},
            r"unknown column 'sigma_H'",
        ),
        ("theta_deg,H_stop\n22,5\n", {"grain_diameter_mm": 0.5}, r"H_stop is in grain diameters"),
    ],
)
def test_millimetre_errors_name_the_file_and_line(tmp_path, text, kwargs, message):
    with pytest.raises(ValueError, match=message):
        jc.load_hstop_csv(_csv(tmp_path, text), **kwargs)


@pytest.mark.slow  # the batched step is a program of its own (about 20 s to compile)
def test_multistart_descends_every_start_and_keeps_the_best():
    """Four starts (the paper's parameters and three drawn within a factor 3) on the
    Pouliquen & Forterre law, b and z0 free: one batched program; every descent reaches the
    single fit's minimum, so the report says 4 of 4, and the fit refined from the best end
    is the single fit's to 1e-6."""
    d = jc.load_hstop_csv(os.path.join(FITS, "pouliquen_forterre_2002_glass.csv"))
    single = jc.fit(d)
    # 6 steps from the paper's parameters, each trial point's folds tracked from their
    # linear prediction (13 when they started from the last point's folds: a step that
    # moved a fold past the tracking's trust scale failed, and the damping grew instead)
    assert single.converged and single.n_steps <= 8, (single.n_steps, single.message)
    res = jc.fit(d, starts=4)
    ms = res.multistart
    assert ms.starts.shape == ms.ends.shape == (4, 2) and ms.converged.all() and ms.same.all()
    np.testing.assert_allclose(ms.starts[0], [0.111, 0.5])  # the first start is params0
    assert np.all(np.max(np.abs(np.log(ms.starts[1:] / ms.starts[0])), axis=1) <= np.log(3))
    for n in ("b", "z0"):
        np.testing.assert_allclose(
            float(getattr(res.params, n)), float(getattr(single.params, n)), rtol=1e-6
        )
    np.testing.assert_allclose(ms.ends, np.tile(ms.ends[ms.best], (4, 1)), rtol=1e-4)
    assert "[[Multi-start]] 4 starts in one batched program" in str(res)
    assert "4 reached the best minimum" in str(res)
    assert json.loads(json.dumps(res.to_dict()))["multistart"]["best"] == ms.best


def test_multistart_draws_around_the_start_and_drops_starts_without_folds(monkeypatch):
    """The starts: params0 first, the others within the factor in the free parameters
    only. A start where no fold is found is a lane lost from the outset (the others go on);
    if every start is, the first error is raised. (`_start` stubbed: no compilation.)"""
    from jaxchute import _multistart
    from jaxchute._inputs import prepare_params

    free = ("b", "z0")
    z0 = _fit.z_of(prepare_params(jc.Params()), free)
    zs = np.asarray(_multistart.draw_starts(z0, free, 5, 3.0, seed=1))
    np.testing.assert_array_equal(zs[0], z0)
    moved = np.abs(zs[1:] - zs[0])
    b, z = _fit.FITTABLE.index("b"), _fit.FITTABLE.index("z0")
    others = [i for i in range(len(_fit.FITTABLE)) if i not in (b, z)]
    assert np.all(moved[:, [b, z]] <= np.log(3.0)) and np.all(moved[:, others] == 0)
    assert np.all(moved[:, [b, z]] > 0)

    d = jc.HstopData([22.0, 25.0], [10.0, 4.0])
    base = prepare_params(jc.Params())
    problem, _ = _fit._problem_of(d, free, "theta", {}, base, _fit._wrapped(None), Options())
    calls = []

    def start(problem, data):
        calls.append(None)
        if len(calls) == 2:
            raise RuntimeError("fit: theta_stop failed at the starting parameters")
        return jnp.zeros((len(data), 2)), jnp.ones(len(data))

    monkeypatch.setattr(_multistart, "_start", start)
    lanes = _multistart._initial_lanes(problem, d, jnp.asarray(zs[:3]), problem.optimizer)
    assert lanes.lost.tolist() == [False, True, False]
    assert lanes.active.tolist() == [True, False, True]

    def never(problem, data):
        raise RuntimeError("fit: theta_stop failed at the starting parameters")

    monkeypatch.setattr(_multistart, "_start", never)
    with pytest.raises(RuntimeError, match="theta_stop failed at the starting"):
        _multistart._initial_lanes(problem, d, jnp.asarray(zs[:3]), problem.optimizer)


@pytest.mark.slow  # a four-parameter fit with its profiles, twice (about 2 minutes)
def test_a_profile_below_the_minimum_restarts_the_fit():
    """The shipped synthetic set, a, b, beta, z0 free: the descent converges to a local
    minimum of the flat a-beta valley (chi2 9.0096), and a profile refit finds chi2 lower;
    the fit restarts from it and says so, and then no point of any profile lies below the
    minimum reported."""
    res = jc.fit(NOISY, jc.Params(), ("a", "b", "beta", "z0"), intervals=True)
    assert res.converged and "restarted from a profile refit" in res.message
    for name, (values, rise) in res.profiles.items():
        assert np.min(rise) >= -1e-3, name
    assert res.chi2 < 9.0  # 9.0096 where the first descent stopped


def test_levenberg_marquardt_ends_where_the_residuals_are_orthogonal_to_the_jacobian():
    """Rosenbrock's curved valley with a third residual that stays nonzero at the minimum,
    driven as `fit` drives its optimiser (loss, gradient and state after each step, then
    `_step_verdict`): it ends on the orthogonality test, within 1e-3 standard errors of
    scipy's least-squares minimum, and the reducible fraction of chi2 it reports is numpy's
    projection of r on J's columns (a zero column, as a frozen parameter's, included)."""
    from scipy.optimize import least_squares

    from jaxchute._fit import _reducible, _step_verdict, levenberg_marquardt

    def residuals(z):
        return jnp.array([10.0 * (z[1] - z[0] ** 2), 1.0 - z[0], 0.3 * (z[0] + z[1] - 1.0)])

    rng = np.random.default_rng(3)
    J, r = rng.normal(size=(6, 3)), rng.normal(size=6)
    J[:, 1] = 0.0
    q, _ = np.linalg.qr(J[:, [0, 2]])
    expected = np.sum((q.T @ r) ** 2) / np.sum(r**2)
    np.testing.assert_allclose(
        float(_reducible(jnp.asarray(J), jnp.asarray(r))), expected, rtol=1e-12
    )

    opt, tol = levenberg_marquardt(), _Tolerances(gtol=1e-8, ftol=1e-10, xtol=1e-10)
    value_fn = jax.jit(lambda z: jnp.sum(residuals(z) ** 2))
    z, g0, verdict = jnp.array([-1.2, 1.0]), None, None
    state = opt.init(z)
    for _ in range(200):
        r, J = residuals(z), jax.jacfwd(residuals)(z)
        g = 2.0 * J.T @ r
        upd, state = opt.update(g, state, z, residuals=r, jacobian=J, value=value_fn(z),
                                value_fn=value_fn)  # fmt: skip
        gnorm = float(jnp.linalg.norm(g))
        g0 = gnorm if g0 is None else g0
        verdict = _step_verdict(state, float(value_fn(z)), gnorm, g0, tol)
        z = z + upd
        if verdict is not None:
            break
    assert verdict is not None and verdict[0] and "orthogonal to the Jacobian" in verdict[1]
    ref = least_squares(lambda z: np.asarray(residuals(jnp.asarray(z))), [-1.2, 1.0],
                        xtol=1e-15, ftol=1e-15, gtol=1e-15).x  # fmt: skip
    # chi2 reducible by 1e-8 of itself: at most about 1e-4 of a standard error from the
    # minimum (the distance in standard errors is sqrt(reducible chi2 / s2))
    J = np.asarray(jax.jacfwd(residuals)(jnp.asarray(ref)))
    s2 = np.sum(np.asarray(residuals(jnp.asarray(ref))) ** 2) / (3 - 2)
    stderr = np.sqrt(np.diag(np.linalg.inv(J.T @ J)) * s2)
    assert np.max(np.abs(np.asarray(z) - ref) / stderr) < 1e-3


def _gap_problem(fixed, mode):
    """What `_fit._fold_curve_gap` reads of a fit's problem."""
    import types

    weight = np.ones(len(fixed))
    return types.SimpleNamespace(options=Options(), fixed=fixed, weight=weight, mode=mode)


@pytest.mark.slow  # compiles h_stop's programs (single shooting's, the fold curve's), 30 s
def test_folds_beyond_the_switch_are_checked_with_residual_H():
    """With residual "H" the points whose fold lies beyond fold_H_switch are checked against
    `h_stop` (its fold curve). At the paper's parameters single shooting's continuation
    from 21 to 20.1 deg found H = 63.12, another branch's fold, where h_stop(20.1) =
    60.359, until the search checked each fold as a birth (2026-12-18): it now finds the
    fold curve's, and the check agrees; given 63.12 as if accepted, it must see it."""
    theta = np.deg2rad(np.array([21.0, 20.1]))
    params = jc.Params()
    u, ok = _fit._full(theta, params, Options(), "H")
    problem = _gap_problem(theta, "H")
    H = np.exp(np.asarray(u)[:, 1])
    reference = float(jc.h_stop(20.1, params))
    np.testing.assert_allclose(reference, 60.359, rtol=1e-4)
    assert bool(np.asarray(ok).all())
    np.testing.assert_allclose(H[1], reference, rtol=1e-9)
    assert _fit._fold_curve_gap(problem, params, u, ok, None)[:2] == (1, 0)
    wrong = np.asarray(u).copy()
    wrong[1, 1] = np.log(63.124)
    n_beyond, n_differ, worst = _fit._fold_curve_gap(problem, params, wrong, ok, None)
    assert (n_beyond, n_differ) == (1, 1)
    H = np.exp(wrong[:, 1])
    np.testing.assert_allclose(worst, abs(np.log(H[1] / reference)), rtol=1e-6)


# Last in the file: the two tests below run theta_stop's program, which the other worker
# compiles early (test_states.py's jammed point), so that this one loads it instead of
# compiling a copy of it at the same moment (about 20 s of CI).


def test_fold_curve_equals_bracketed_theta_stop_and_the_oracle(synthetic_exact):
    """The fit's folds (continuation along the data from the thinnest layer, bracketing as
    the fallback) are the folds the bracketing search finds from scratch at each point,
    and the oracle's (to 1e-11 relative, measured 5e-12)."""
    H = synthetic_exact.H_stop
    u, ok = _fit._solve_all(jnp.asarray(H), TRUTH, Options(), "theta")
    assert ok.all()
    np.testing.assert_allclose(np.rad2deg(u[:, 1]), synthetic_exact.theta_deg, rtol=1e-11)
    for i in (0, 4, 9):  # H = 1.5 (the chain's bracketed start), 6.45, 40
        out = jc.theta_stop(float(H[i]), TRUTH, full_output=True)
        assert out.result == jc.RESULTS.successful
        np.testing.assert_allclose(np.rad2deg(u[i, 1]), float(out.theta_stop_deg), rtol=1e-12)


def test_folds_beyond_the_switch_are_checked_against_the_fold_curve():
    """The fit's folds are single shooting's everywhere, which is trusted up to
    fold_H_switch = 40 only. At the issue's first fitted parameter set, H = 75, the
    bracketing search's fold is 1.5 deg off the fold curve's theta_stop. It was `ok` until
    the search checked each fold as a birth (2026-12-18: the pair's upper root just above
    it is unstable, and the search now refuses it); the final check is given it as if
    accepted and must see it (the fit then does not converge). At the paper's parameters
    single shooting is right at H = 60 (to 1e-9 deg), and the check agrees. Ten points, nine
    of them thinner than the switch: the shape of the synthetic data's fold programs."""
    cases = [
        (jc.Params(a=4.70, b=0.587, beta=2.49, z0=0.107, alpha0=0.05), 75.0, 1),
        (jc.Params(), 60.0, 0),
    ]
    for params, thick, wrong in cases:
        H = np.append(np.linspace(12.0, 36.0, 9), thick)
        u, ok = _fit._full(H, params, Options(), "theta", True)
        assert list(np.asarray(ok)) == [True] * 9 + [not wrong]
        ok = np.full(10, True)
        anchor = _fit._anchor(H, params, Options(), "theta")
        problem = _gap_problem(H, "theta")
        n_beyond, n_differ, worst = _fit._fold_curve_gap(problem, params, u, ok, anchor)
        assert (n_beyond, n_differ) == (1, wrong)
        reference = float(jc.theta_stop(thick, params))  # the chain, from theta_stop's start
        gap = abs(np.rad2deg(float(u[-1, 1])) - reference)
        np.testing.assert_allclose(np.rad2deg(worst), gap, rtol=1e-6, atol=1e-9)
        assert gap > 1.0 if wrong else gap < 1e-9
