"""The ``benchfit simulate`` command."""

import csv
import json
import subprocess
import sys

import pytest

from benchfit.cli import main
from tests.conftest import EXAMPLE, PAPER

#: a campaign config that loads (the compile note waits for one: a mistaken config compiles nothing)
CONFIG = str(EXAMPLE)

ARGS = ["simulate", *[f"--{k}={v}" for k, v in PAPER.items()]]


def test_steady_point_json(capsys):
    assert main([*ARGS, "--q", "0.15", "--omega", "1.1175128822", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out) == 1
    pt = out[0]
    assert set(pt) >= {"q", "omega", "amplitude", "peak"}
    assert 1.01 * 4.0186 < pt["amplitude"] < 1.15 * 4.0186
    assert pt["friction_law"].startswith("exact Coulomb")


def test_peak_over_frequency_json(capsys):
    assert main([*ARGS, "--q", "0.005", "0.15", "--workers", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [pt["q"] for pt in out] == [0.005, 0.15]
    assert out[0]["regime"] == "stick"
    assert out[1]["omega"] > 1.1


def test_transient_csv(tmp_path, capsys):
    path = tmp_path / "tr.csv"
    assert main([*ARGS, "--q", "0.15", "--omega", "1.1175128822", "--transient-csv", str(path),
                 "--periods", "50"]) == 0
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0].keys() >= {"t", "u", "y", "u_minus_y", "slipping"}
    assert len(rows) > 50 * 60
    assert "transient written" in capsys.readouterr().out


def test_2d_json(capsys):
    assert main([*ARGS, "--q", "0.3", "--dim", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out[0]["regime"] == "full slip"


def test_unconverged_point_exit_1(capsys, monkeypatch):
    import benchfit.simulate as sim
    from benchfit.simulate import steady

    real = steady.steady_state
    monkeypatch.setattr(sim, "steady_state", lambda *a, **k: real(*a, **{**k, "max_iter": 1, "tol": 1e-16}))
    assert main([*ARGS, "--q", "0.15", "--omega", "1.1175128822", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out[0]["converged"] is False and out[0]["amplitude"] is None


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--q", "-0.1"], "expected a number from 0 to 1e+06"),
        (["--q", "0.1", "--omega", "0"], "expected a number from 0 (exclusive) to 100"),
        (["--q", "0.1", "--workers", "0"], "expected an integer from 1 to 256"),
        (["--q", "x"], "expected a number"),
        ([], "required: --q"),
    ],
)
def test_bad_arguments(extra, needle):
    proc = subprocess.run([sys.executable, "-m", "benchfit.cli", *ARGS, *extra],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert needle in proc.stderr


def test_first_run_says_the_simulator_is_compiled_once(monkeypatch, capsys):
    from benchfit.cli import _compile_note, build_parser
    from benchfit.simulate import fast, steady_state

    steady_state(**{"eps": 0.073, "p": 0.34, "xi1": 0.0013, "xi2": 0.006}, q=0.15, omega=1.1175)
    assert not fast.needs_compiling()  # compiled in this process (or loaded from the cache)
    monkeypatch.setattr(fast, "needs_compiling", lambda: True)
    monkeypatch.delenv("BENCHFIT_PURE_PYTHON", raising=False)
    parser = build_parser()
    _compile_note(parser.parse_args(["run", CONFIG]))
    assert "compiling the simulator once" in capsys.readouterr().err
    _compile_note(parser.parse_args(["run", CONFIG, "--quiet"]))
    _compile_note(parser.parse_args(["model", "--eps", "0.07", "--p", "0.3", "--xi1", "0.001", "--xi2", "0.006"]))
    assert capsys.readouterr().err == ""


def test_each_command_compiles_the_kernel_families_it_reaches_in_order(monkeypatch, capsys):
    from benchfit.cli import _compile_note, build_parser
    from benchfit.simulate import fast, forced, forced2d, jenkins2d

    monkeypatch.delenv("BENCHFIT_PURE_PYTHON", raising=False)
    for mod in (fast, forced, forced2d, jenkins2d):  # a fresh installation: nothing compiled
        monkeypatch.setattr(mod, "needs_compiling", lambda: True)
    monkeypatch.setattr(fast, "kernel_needs_compiling", lambda kernel: True)
    parser = build_parser()
    assert _compile_note(parser.parse_args(["run", CONFIG, "--quiet"])) == [
        "rigid", "elastic", "forced", "forced2d", "elastic2d"]
    assert capsys.readouterr().err == ""  # --quiet: the families still, without the note
    assert _compile_note(parser.parse_args(["stage", "operation", CONFIG, "--dir", "d"])) == [
        "forced", "forced2d", "elastic2d"]
    assert "partly in a second process" in capsys.readouterr().err or _ahead_cpus() < 2
    assert _compile_note(parser.parse_args(["stage", "analysis", CONFIG, "--dir", "d", "--workers", "1"])) == [
        "rigid", "elastic"]
    assert "second process" not in capsys.readouterr().err  # one worker: all in this process
    assert _compile_note(parser.parse_args(["stage", "project", CONFIG, "--dir", "d"])) == []


def _ahead_cpus():
    from benchfit.cpus import available_cpus

    return available_cpus()


def test_the_issue_32_point_converges_and_says_how(capsys):
    """Just below the plateau edge of a light tube Newton alone does not converge (issue 32): the command
    converges there (exit 0) and says the orbit came from the time march; in JSON, its path."""
    args = ["simulate", "--eps", "0.068", "--p", "0.37", "--xi1", "0.0012195", "--xi2", "0.0065", "--q", "0.3635",
            "--omega", "1.166"]
    assert main(args) == 0
    assert "time march, then Newton" in capsys.readouterr().out
    assert main([*args, "--json"]) == 0
    pt = json.loads(capsys.readouterr().out)[0]
    assert pt["converged"] and pt["path"] == "march + newton" and pt["amplitude"] == pytest.approx(3.8246, rel=1e-4)
