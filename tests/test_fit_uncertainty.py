"""What a fit says about its uncertainty: profile-likelihood intervals checked against chi2
recomputed from scratch by `theta_stop`, Gaussian priors against their closed form, the
report, the convergence tests, and a fit that cannot converge saying why."""

import json
import os

import numpy as np
import pytest

import jaxchute as jc
from jaxchute import _profile
from jaxchute._fit import _Tolerances

FITS = os.path.join(os.path.dirname(__file__), "..", "fits")
NOISY = os.path.join(FITS, "synthetic_jaxchute.csv")  # sigma_theta_deg = 0.02 deg
TRUTH = dict(a=1.5, b=0.09, beta=1.8, alpha0=0.05, z0=0.8)  # as fits/make_datasets.py
START = jc.Params(**{**TRUTH, "z0": 0.7})


def _chi2(data, params):
    """chi2 from scratch: theta_stop at every data point (no tracking, no fit code)."""
    model = np.array([float(jc.theta_stop(float(H), params)) for H in data.H_stop])
    return float(np.sum(((model - data.theta_deg) / data.sigma_theta_deg) ** 2))


@pytest.fixture(scope="module")
def z0_fit():
    return jc.fit(NOISY, START, ("z0",), intervals=True)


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
        rise = _chi2(data, jc.Params(**{**TRUTH, "z0": edge})) - chi2_min
        assert abs(rise - 1.0) < 2e-3, (edge, rise)
    # chi2 is nearly quadratic in z0 here: the interval is +- one Gauss-Newton error
    np.testing.assert_allclose([z0 - lo, hi - z0], r.stderr["z0"], rtol=0.05)


def test_a_prior_combines_with_the_data_as_gaussians(z0_fit):
    """A Gaussian prior on a parameter the data fix nearly linearly: the answer and its
    error are the inverse-variance combination of the data's and the prior's."""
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
        got = _profile._edge(None, Best(), 0, sign, 0.2, 0.0, 1.0, tol)
        if open_below and sign < 0:
            assert got == -np.inf
            continue
        want = brentq(lambda x: profile(x) - 1.0, 0.0, sign * 0.5)
        np.testing.assert_allclose(got, want, atol=1e-3)


def test_a_fit_that_cannot_converge_says_why():
    """Stopped by max_steps, a fit names the combination still moving (the weakest
    Gauss-Newton direction) and what to do about it: here z0 is well determined (a 1 %
    standard error), so more steps."""
    r = jc.fit(NOISY, START, ("z0",), max_steps=1)
    assert not r.converged
    assert "max_steps = 1 reached; still moving along (+1.00 log z0" in r.message
    assert r.message.endswith(": raise max_steps")
