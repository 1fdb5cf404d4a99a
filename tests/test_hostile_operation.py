"""Hostile and edge-case input to the operation what-if and the newer features: each case of the catalogue, from a
copy of the example campaign, gives the right result or one line naming the record, file or key with its exit code,
no traceback and nothing left behind."""

import json

import numpy as np
import pytest

from benchfit.cli import main
from tests.conftest import _copy_example

HALF_BW = 106e6 / (2 * 5e6)  # the example's operating half-bandwidth, Hz: phase (rad) = atan(detuning / HALF_BW)


def _one_record_campaign(folder, phase_v, *, sample_rate=1000, extra="", operation=True):
    """The fast example campaign with one online record, ``phase_v`` (detector volts at 1 V/rad), as cav1, and a
    small operation what-if (1D, scales 1 and the safety factor, 2 realisations)."""
    cfg = _copy_example(folder, operation=operation)
    np.savetxt(folder / "example_106mhz" / "online_cav1.tsv", phase_v, header="hostile", fmt="%.8g")
    text = cfg.read_text()
    head, _, rest = text.partition("  records:\n")
    _, _, tail = rest.partition("\ntruth:")
    text = (head + extra + "  records:\n    - name: cav1\n      file: example_106mhz/online_cav1.tsv\n"
            f"      columns: {{phase_v: 0}}\n      sample_rate_hz: {sample_rate}\n\ntruth:" + tail)
    if operation:
        text = text.replace("  realisations: 4", "  realisations: 2").replace("  scales: [1, 5]",
                                                                             "  scales: [1]\n  dims: [1]")
    cfg.write_text(text)
    return cfg


def _white(seconds=60.0, fs=1000, rms_hz=0.8, seed=5):
    det = rms_hz * np.random.default_rng(seed).standard_normal(int(seconds * fs))
    return np.arctan(det / HALF_BW)


def test_white_noise_campaign_exits_1_names_the_record_and_recommends_nothing(tmp_path, capsys):
    """Catalogue 1: a record of white noise (no mode at all). The what-if used to invent a mode at 72 Hz, call
    the closure consistent and recommend the 45 g damper, exit 0."""
    cfg = _one_record_campaign(tmp_path, _white())
    assert main(["run", str(cfg), "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "excitation not determined for cav1" in out
    run = tmp_path / "runs" / "camp" / "run-001"
    doc = json.loads((run / "operation.json").read_text())
    [e] = doc["excitation"]
    assert not e["reliable"] and not e["mode_accepted"]
    assert "does not show the mode" in e["unreliable_because"][0]
    failed = {c["check"] for c in e["mode_checks"] if not c["passed"]}
    assert {"stands_out", "level_determined"} <= failed, failed
    assert doc["rows"] == [] and doc["closure"] == []
    for rec in doc["recommendation"].values():
        assert rec["recommended_g"] is None and "no record shows the mode" in rec["summary"]
    report = (run / "report.md").read_text()
    assert "no weight recommended" in report and "81.54 +/- 10 %" in report  # the bench's prediction, quoted
    # the run says so again when it is up to date
    assert main(["run", str(cfg), "--quiet"]) == 1


def test_a_mode_cut_by_the_decimation_filter_is_refused(tmp_path, capsys):
    """Catalogue 2: decimate: 5 on the example's 1 kHz cav1 puts the anti-alias filter's edge at 80 Hz, into the
    81.5 Hz mode; the what-if used to fit a 77.6 Hz mode with a force 8 times too low and call it reliable."""
    cfg = _copy_example(tmp_path, operation=True)
    text = cfg.read_text().replace("      sample_rate_hz: 1000\n", "      sample_rate_hz: 1000\n      decimate: 5\n", 1)
    cfg.write_text(text)
    assert main(["run", str(cfg), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cav1" in err[0] and "filter's edge at 80 Hz" in err[0], err
    assert not (tmp_path / "runs" / "camp" / "run-001").exists()
    assert not list((tmp_path / "runs" / "camp").glob(".*"))  # nothing half-written left


def test_a_dead_channel_is_refused_by_name(tmp_path, capsys):
    """Catalogue 5: a constant record used to be Gaussian, stuck, with a margin of 1.5e18."""
    cfg = _one_record_campaign(tmp_path, np.zeros(60000), operation=False)
    assert main(["run", str(cfg), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "online_cav1.tsv" in err[0] and "dead channel" in err[0], err


def test_microphonics_with_the_run_refuses_a_decimation_that_removes_the_mode(finished_example_run, capsys):
    """Catalogue 2: ``microphonics --decimate 20 --run RUN`` used to analyse cav1 without its mode (rms 0.074
    instead of 0.800) with no warning, although the run says where the mode is."""
    rec = str(finished_example_run.parents[2] / "example_106mhz" / "online_cav1.tsv")
    base = ["microphonics", rec, "--sample-rate", "1000", "--k-v-per-rad", "1", "--loaded-q", "5e6", "--f-r",
            "106e6", "--run", str(finished_example_run), "--quiet"]
    assert main([*base, "--decimate", "20"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "online_cav1" in err[0] and "81.5" in err[0] and "decimate less" in err[0], err
    assert main([*base, "--decimate", "2", "--json"]) == 0  # 500 Hz: the mode is well inside the band
    [r] = json.loads(capsys.readouterr().out)
    assert r["peaks"][0]["freq_hz"] == pytest.approx(81.5, abs=0.3) and r["peaks"][0]["kind"] == "broadband mode"
    assert r["rms_hz"] > 0.7  # 0.800 undecimated: the floor above 200 Hz is filtered out, the mode is not
