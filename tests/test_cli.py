"""The command line through `jaxchute.cli.main`: every class of bad argument (exit code 2,
one line naming the flag, nothing written), and the output of the subcommands whose
programs the other tests compile (the rest, slow, in `-m slow`)."""

import csv
import json
import os

import numpy as np
import oracle
import pytest
from conftest import CACHE

from jaxchute import cli

FITS = os.path.join(os.path.dirname(__file__), "..", "fits")
SYNTHETIC = os.path.join(FITS, "synthetic_jaxchute.csv")


@pytest.fixture(autouse=True)
def _shared_cache(monkeypatch):
    """The CLI switches the persistent cache on: keep it on the run's shared cache."""
    monkeypatch.setenv("JAXCHUTE_CACHE_DIR", CACHE)


def _main(argv, capsys):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _rows(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


BAD = [
    (["state", "--H", "-1", "--theta", "22"], "--H = -1.0"),
    (["state", "--H", "40", "--theta", "95"], "--theta = 95.0"),
    (["state", "--H", "40", "--theta", "nan"], "--theta = nan"),
    (["state", "--H", "abc", "--theta", "22"], "--H: invalid float value: 'abc'"),
    (["state", "--H", "40"], "--theta"),
    (["state", "--H", "40", "--theta", "22", "--a", "-3"], "--a: Params.a = -3.0"),
    (["state", "--H", "40", "--theta", "22", "--beta", "0.5"], "--beta: Params.beta = 0.5"),
    (["state", "--H", "40", "--theta", "22", "--alpha0", "1.5"], "--alpha0: Params.alpha0"),
    (["state", "--H", "40", "--theta", "22", "--momentum", "x"], "--momentum: invalid choice"),
    (["phase-diagram", "--theta", "10:100:10"], "--theta = 90.0"),
    (["phase-diagram", "--theta", "21:24"], "--theta must be START:STOP:STEP or V1,V2,..."),
    (["phase-diagram", "--theta", "24:21:1"], "--theta: need START <= STOP"),
    (["phase-diagram", "--theta", "21:24:1", "--H", "0:10:3"], "--H = 0.0"),
    (["phase-diagram", "--theta", "21:24:1", "--H", "5,x"], "--H must be START:STOP:STEP"),
    (["phase-diagram", "--theta", "21,95", "--H", "5,10"], "--theta = 95.0"),
    (["phase-diagram", "--theta", "21:24:1", "--format", "xml"], "--format: invalid choice"),
    (["sensitivity", "--theta", "21:inf:1"], "--theta must be finite"),
    (["fit", SYNTHETIC, "--free", "a,k"], "--free: Argument `free` names 'k'"),
    (["fit", SYNTHETIC, "--free", "a,a"], "--free: Argument `free` = ('a', 'a') repeats"),
    (["fit", SYNTHETIC, "--max-steps", "0"], "--max-steps = 0"),
    (["fit", SYNTHETIC, "--starts", "0"], "--starts = 0 must be >= 1"),
    (["fit", SYNTHETIC, "--starts", "4", "--start-factor", "1"], "--start-factor = 1.0"),
    (["fit", SYNTHETIC, "--prior", "beta=1.5:0.3"], "--prior: Argument `prior` names 'beta'"),
    (["fit", SYNTHETIC, "--prior", "z0=x:1"], "--prior: 'z0=x:1' is not name=mean:sigma"),
    (["fit", SYNTHETIC, "--prior", "z0=0.5:-1"], "--prior: Argument `prior` of 'z0': sigma"),
    (["fit", SYNTHETIC, "--residual", "h"], "--residual: invalid choice"),
    (["fit", "no_such_file.csv"], "no_such_file.csv: cannot read"),
    (["fit", SYNTHETIC, "--grain-diameter-mm", "0.5"], "--grain-diameter-mm = 0.5: "),
    (["nope"], "invalid choice: 'nope'"),
]


def _exit_code(argv):
    """`main`'s return value, or the code of argparse's own exit (`SystemExit`)."""
    try:
        return cli.main(argv)
    except SystemExit as e:
        return e.code


@pytest.mark.parametrize("argv,message", BAD, ids=[" ".join(a[:3]) for a, _ in BAD])
def test_bad_arguments_exit_2_with_one_line_and_write_nothing(argv, message, tmp_path, capsys):
    out_dir = tmp_path / "out"
    code = _exit_code(argv + ["--out", str(out_dir)])
    out, err = capsys.readouterr()
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxchute: error: "), err
    assert message in lines[0], lines[0]
    assert not out_dir.exists()


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    code, out, err = _main(["state", "--H", "40", "--theta", "22.5", "--out", str(afile)], capsys)
    assert code == 2 and "--out" in err and "is an existing file" in err


def test_state_prints_every_root_and_writes_the_stable_profile(tmp_path, capsys):
    code, out, err = _main(
        ["state", "--H", "40", "--theta", "22.5", "--out", str(tmp_path)], capsys
    )
    assert code == 0
    lines = out.splitlines()
    assert lines[0] == "H = 40, theta = 22.5 deg: 4 flowing-state root(s); status: converged"
    table = [line.split() for line in lines[2:6]]
    expected = oracle.roots(40.0, np.deg2rad(22.5))
    # printed to 7 significant digits (%12.6e)
    np.testing.assert_allclose([float(r[0]) for r in table], expected, rtol=1e-6)
    assert [r[-1] for r in table] == ["no", "no", "no", "yes"]  # only the largest is stable
    assert lines[6].startswith("stable flowing state: tH = ")
    tH = float(lines[6].split("tH = ")[1].split(",")[0])
    np.testing.assert_allclose(tH, expected[-1], rtol=1e-9)
    head, rows = _rows(tmp_path / "state_H40_theta22.5.csv")
    assert head == ["z", "t", "phi", "p", "sigma", "v"]
    z, t = rows[:, 0], rows[:, 1]
    np.testing.assert_allclose(z, np.linspace(0.0, 40.0, len(z)), atol=1e-9)
    ref = oracle.profile(expected[-1], 40.0, np.deg2rad(22.5), n=len(z))
    np.testing.assert_allclose(t, ref[2], rtol=1e-8)  # 12 significant digits in the CSV
    assert (tmp_path / "state_H40_theta22.5.png").stat().st_size > 10_000


def test_state_as_json_with_quiet_prints_only_the_document(capsys):
    argv = ["state", "--H", "40", "--theta", "22.5", "--format", "json", "--quiet"]
    code, out, err = _main(argv, capsys)
    assert code == 0 and err == ""
    doc = json.loads(out)
    expected = oracle.roots(40.0, np.deg2rad(22.5))
    assert doc["status"] == "successful" and doc["n_roots"] == 4 and doc["flowing"]
    assert doc["every_root_sought"]
    np.testing.assert_allclose([r["tH"] for r in doc["roots"]], expected, rtol=1e-9)
    assert [r["stable"] for r in doc["roots"]] == [False, False, False, True]
    np.testing.assert_allclose(doc["stable_tH"], expected[-1], rtol=1e-10)
    assert doc["params"]["a"] == 1.3


def test_a_state_without_an_answer_exits_1_with_one_line(monkeypatch, tmp_path, capsys):
    """A solve whose status is a failure (here forced: no cheap real input fails) is exit
    code 1, one line naming the status, and no files."""
    import equinox as eqx

    import jaxchute as jc

    real = jc.solve

    def failing(*args, **kwargs):
        return eqx.tree_at(lambda s: s.result, real(*args, **kwargs), jc.RESULTS.not_converged)

    monkeypatch.setattr(jc, "solve", failing)
    out_dir = tmp_path / "out"
    argv = ["state", "--H", "40", "--theta", "22.5", "-q", "--out", str(out_dir)]
    code, _, err = _main(argv, capsys)
    assert code == 1
    assert err == "jaxchute: error: no answer at H = 40, theta = 22.5 deg: not_converged\n"
    assert not out_dir.exists()


def test_a_library_error_exits_1_with_one_line(monkeypatch, tmp_path, capsys):
    import jaxchute as jc

    def fit(*args, **kwargs):
        raise RuntimeError("fit: the starting model has a finite H_stop at no data angle\nmore")

    monkeypatch.setattr(jc, "fit", fit)
    out_dir = tmp_path / "out"
    code, out, err = _main(["fit", SYNTHETIC, "-q", "--out", str(out_dir)], capsys)
    assert code == 1 and out == ""
    assert err == "jaxchute: error: fit: the starting model has a finite H_stop at no data angle\n"
    assert not out_dir.exists()


def test_version_and_python_m_jaxchute():
    import importlib.metadata
    import subprocess
    import sys

    run = subprocess.run(
        [sys.executable, "-m", "jaxchute", "--version"], capture_output=True, text=True
    )
    assert run.returncode == 0
    assert run.stdout == f"jaxchute {importlib.metadata.version('jaxchute')}\n"


def test_every_option_has_help_and_shows_its_default():
    parser = cli.build_parser()
    subparsers = next(a for a in parser._actions if a.dest == "command").choices
    assert set(subparsers) == {"state", "phase-diagram", "fit", "sensitivity", "reproduce"}
    for name, sub in subparsers.items():
        for action in sub._actions:
            assert action.help, (name, action.dest)
        text = sub.format_help()
        assert "exit codes:" in text and "2  bad input" in text
        if name != "reproduce":
            assert "--a A                 viscous heating, > 0 (default: 1.3)" in text
    assert "(default: b,z0)" in subparsers["fit"].format_help()


def test_state_says_when_the_stable_state_came_without_its_partner(tmp_path, capsys):
    """At the fitted parameters of Pouliquen & Forterre's law, (34.82, 22.502 deg), the
    scan steps over a pair 1 % wide in tH (`test_second_look.py`): the second look finds
    the stable state, and the output says that its unstable partner is not listed."""
    fitted = ["--a", "3.075", "--b", "0.3443", "--beta", "2.565", "--z0", "0.116"]
    argv = ["state", "--H", "34.82", "--theta", "22.502", *fitted, "--out", str(tmp_path)]
    code, out, _ = _main(argv, capsys)
    assert code == 0
    lines = out.splitlines()
    assert lines[0].startswith("H = 34.82, theta = 22.502 deg: 5 flowing-state root(s)")
    assert "its unstable partner is not listed" in lines[1]
    assert lines[-2].split()[-1] == "yes"  # the largest root, stable


def test_state_of_a_jammed_layer_writes_nothing(tmp_path, capsys):
    out_dir = tmp_path / "out"
    code, out, _ = _main(["state", "--H", "5", "--theta", "22", "--out", str(out_dir)], capsys)
    assert code == 0
    assert "0 flowing-state root(s)" in out and "jammed (only t = 0 is stable)" in out
    assert not out_dir.exists()


def test_sensitivity_writes_h_stop_and_its_derivatives(tmp_path, capsys):
    code, out, _ = _main(["sensitivity", "--theta", "21:24:1", "--out", str(tmp_path)], capsys)
    assert code == 0
    head, rows = _rows(tmp_path / "sensitivity.csv")
    assert head[:2] == ["theta_deg", "H_stop"]
    assert {f"dH_d{n}" for n in ("a", "b", "beta", "alpha0", "z0")} <= set(head)
    np.testing.assert_allclose(rows[:, 0], [21.0, 22.0, 23.0, 24.0])
    # the oracle's H_stop(22 deg) (see oracle.py); the CSV holds 12 significant digits
    np.testing.assert_allclose(rows[1, 1], 10.5676174088, rtol=1e-10)
    # elasticity = (param / H_stop) dH_stop/dparam, column by column
    for n, value in (("a", 1.3), ("z0", 0.5)):
        e = rows[:, head.index(f"elasticity_{n}")]
        d = rows[:, head.index(f"dH_d{n}")]
        np.testing.assert_allclose(e, value * d / rows[:, 1], rtol=1e-9)
    assert (tmp_path / "sensitivity.png").stat().st_size > 10_000
    assert len(out.splitlines()) == 4  # one line per angle; "wrote ..." goes to stderr


@pytest.mark.slow  # 35 s of CI for one subcommand's files (CI time; run with -m slow)
def test_phase_diagram_writes_the_curve_and_the_map(tmp_path, capsys):
    # 4 angles and one H: the programs of the other tests (hstop_curve of 4 angles, a
    # phase_diagram chunk of 4 points, theta_c)
    argv = ["phase-diagram", "--theta", "20.2:23.2:1", "--H", "40:40:1", "--out", str(tmp_path)]
    code, out, _ = _main(argv, capsys)
    assert code == 0
    head, curve = _rows(tmp_path / "hstop.csv")
    assert head == ["theta_deg", "H_stop", "tH"]
    np.testing.assert_allclose(curve[:, 0], [20.2, 21.2, 22.2, 23.2])
    head, rows = _rows(tmp_path / "phase_diagram.csv")
    assert head == ["H", "theta_deg", "flowing", "tH", "n_roots", "every_root_sought"]
    assert np.all(rows[:, 5] == 1)  # H = 40: single shooting, every root
    # the map (each point's states) agrees with the curve (the folds): H = 40 flows where
    # H_stop < 40, i.e. at every angle but 20.2 deg (H_stop = 47.97)
    np.testing.assert_array_equal(rows[:, 2], curve[:, 1] < 40.0)
    np.testing.assert_array_equal(rows[:, 2], [0, 1, 1, 1])
    for name in ("hstop.png", "phase_diagram.png", "hstop_status.txt"):
        assert (tmp_path / name).exists()
    assert "theta_c = 20.00103" in out
    # the fold curve from H = 2 to 1000: its last point is theta_c's thickness
    head, fold = _rows(tmp_path / "hstop_fold_curve.csv")
    assert head[:3] == ["H", "theta_stop_deg", "tH"] and head[-2] == "multiple_shooting"
    np.testing.assert_allclose(fold[[0, -1], 0], [2.0, 1000.0])
    np.testing.assert_allclose(fold[-1, 1], 20.0010319, atol=1e-7)
    assert np.all(fold[:, 3] == 1) and not fold[:, 4:7].any()  # births; no cusp, no turn
    assert head[-1] == "threshold" and np.all(fold[:, -1] == 1)  # each point is theta_stop
    line = f"threshold curve (arclength): {len(fold)} points to H = 1000, theta_stop there "
    assert line + "20.0010319 deg, 0 cusps, 0 turning points (successful)" in out


@pytest.mark.slow  # a fit and its curves: new programs (about 2 minutes)
def test_fit_of_the_synthetic_dataset(tmp_path, capsys):
    code, out, _ = _main(["fit", SYNTHETIC, "--out", str(tmp_path)], capsys)
    assert code == 0
    summary = json.loads((tmp_path / "fit.json").read_text())
    assert summary["converged"]
    for name in ("fit.png", "loss.png", "sensitivity.png", "fit_curve.csv"):
        assert (tmp_path / name).exists()


@pytest.mark.slow  # the main job: every figure of the paper (about 100 s)
def test_reproduce_writes_every_figure_and_its_numbers(tmp_path, capsys):
    code, out, err = _main(["reproduce", "--out", str(tmp_path), "-q", "--format", "json"], capsys)
    assert code == 0 and err == ""
    summary = json.loads(out)
    assert summary == json.loads((tmp_path / "summary.json").read_text())
    curve = summary["hstop_curve"]
    i = curve["theta_deg"].index(22.0)
    # the oracle's H_stop(22 deg) (see oracle.py), from scratch
    np.testing.assert_allclose(curve["H_stop"][i], 10.5676174088, rtol=1e-9)
    assert {e["status"] for e in summary["states"]} == {"successful"}
    assert all(e["roots_stable"].count(True) == 1 for e in summary["states"])
    assert summary["phase_diagram"]["n_disagree"] == 0
    for name in ("fig1_hstop", "fig2_profiles", "velocity_bagnold", "vmax_scaling",
                 "flow_rule", "phase_diagram"):  # fmt: skip
        assert (tmp_path / f"{name}.png").stat().st_size > 20_000, name
    # the text form (without --format json) of the same summary: one line per angle, the
    # thresholds and the phase diagram's count
    cli._print_reproduce(summary)
    text = capsys.readouterr().out.splitlines()
    assert len(text) == 1 + len(summary["states"]) + 1 + 4 + 1
    assert text[-6].startswith(f"theta_inf = {summary['theta_inf_deg']:.6f} deg, theta_c = ")
    assert text[-4] == f"H_stop(22 deg) = {curve['H_stop'][i]:.8g}"  # of 21, 22, 25, 30
    pm = summary["phase_diagram"]
    flow = f"{pm['n_flowing']} of {pm['n_points']} points flow"
    assert text[-1] == f"phase diagram: {flow}; 0 disagree with H_stop(theta)"
