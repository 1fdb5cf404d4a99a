"""The ``benchfit model`` command: JSON contract and one-line errors."""

import json
import subprocess
import sys

import pytest

from benchfit.cli import main

ARGS = ["model", "--eps", "0.073", "--p", "0.34", "--xi1", "0.0013", "--xi2", "0.006"]


def test_json_thresholds(capsys):
    assert main([*ARGS, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"omega1", "zeta", "A1", "q1", "q2", "q3"}
    assert out["omega1"] == pytest.approx(1.1175, rel=5e-5)
    assert out["A1"] == pytest.approx(4.0186, rel=5e-5)
    assert out["q1"] == pytest.approx(0.02017, rel=5e-4)
    assert out["q2"] == pytest.approx(1.2934, rel=5e-5)
    assert out["q3"] == pytest.approx(1.2837, rel=5e-5)


def test_json_2d_has_delta(capsys):
    assert main([*ARGS, "--dim", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["q3"] == pytest.approx(1.0104, rel=5e-5)
    assert out["q2"] == pytest.approx(1.0116, rel=5e-5)
    assert "delta" in out


def test_response_points_with_physical_units(capsys):
    argv = [*ARGS, "--q", "0.01", "0.5", "2", "--k1", "1.11e5", "--phi-d", "0.31",
            "--mu-n", "0.412", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert [pt["q"] for pt in out["response"]] == [0.01, 0.5, 2.0]
    assert out["response"][1]["A"] == pytest.approx(out["A1"])
    assert out["response"][1]["U_m"] == pytest.approx(out["A1"] * 0.31 * 0.412 / 1.11e5)
    assert out["response"][2]["F_n"] == pytest.approx(2 * 0.31 * 0.412)
    assert out["stability_boundary_force_n"] == pytest.approx(4 / 3.141592653589793 * 0.31 * 0.412)


def test_text_output_is_readable(capsys):
    assert main([*ARGS, "--q", "0.5"]) == 0
    text = capsys.readouterr().out
    assert "A1 (slip-onset amplitude, Eq. 5)" in text and "4.01858" in text


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--eps", "0.5"], "p must exceed eps"),
        (["--xi1", "nan"], "expected a finite number"),
        (["--xi1", "abc"], "expected a number"),
        (["--q", "-1"], "expected a number from 0 to 1e+06"),
        (["--k1", "1e5"], "need all of --k1, --phi-d and --mu-n"),
        (["--dim", "3"], "invalid choice"),
    ],
)
def test_bad_arguments_one_line_exit_2(extra, needle):
    proc = subprocess.run(
        [sys.executable, "-m", "benchfit.cli", *ARGS, *extra],
        capture_output=True, text=True, check=False,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert needle in lines[0]
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""
