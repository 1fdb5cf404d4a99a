"""The Python API: load, run in memory, the same numbers as `benchfit run`, results as data."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import benchfit
from benchfit.cli import main
from tests import campaigns

SRC = Path(__file__).resolve().parents[1] / "src" / "benchfit"


def _same_projection(a, b):
    """Equal to the 10 significant digits projection.csv keeps."""
    assert list(a.columns) == list(b.columns)
    labels = ("critically_coupled", "contact")
    num = [c for c in b.columns if c not in labels]
    np.testing.assert_allclose(a[num].to_numpy(float), b[num].to_numpy(float), rtol=1e-9)
    for c in labels:
        assert a[c].tolist() == b[c].tolist()


def test_issue_example_equals_benchfit_run(campaign, tmp_path, capsys):
    cfg, _ = campaign
    result = benchfit.load_campaign(cfg).run()
    assert result.run_dir is None and not (tmp_path / "runs").exists()  # nothing written
    report = result.fit.fit_report()
    assert report.startswith("[[Model]]") and "[[Determination]]" in report and "d_w_60g_hz" in report
    assert main(["run", str(cfg), "--quiet"]) == 0
    _same_projection(result.projection, pd.read_csv(tmp_path / "runs" / "camp" / "run-001" / "projection.csv"))
    fit_json = json.loads((tmp_path / "runs" / "camp" / "run-001" / "fit.json").read_text())
    assert fit_json["converged"] == result.determined is True
    assert [w["mu_n"]["value"] for w in fit_json["weights"]] == pytest.approx(
        [w["mu_n"]["value"] for w in result.fit_json["weights"]], rel=1e-12)


def test_run_with_out_dir_is_benchfit_run_and_to_dir_writes_the_same_files(campaign, tmp_path):
    cfg, _ = campaign
    c = benchfit.load_campaign(cfg)
    written = c.run(out_dir=tmp_path / "out")
    assert written.run_dir == tmp_path / "out" / "camp" / "run-001"
    again = c.run(out_dir=tmp_path / "out")  # unchanged: the last run, its results read back
    assert again.run_dir == written.run_dir and again.stages["analysis"] == "reused"
    _same_projection(again.projection, pd.read_csv(written.run_dir / "projection.csv"))
    folder = written.to_dir(tmp_path / "mine")
    run_files = {p.relative_to(written.run_dir).as_posix() for p in written.run_dir.rglob("*")}
    own_files = {p.relative_to(folder).as_posix() for p in folder.rglob("*")}
    assert own_files == run_files
    with pytest.raises(benchfit.ConfigError, match="exists already"):
        written.to_dir(folder)


def test_results_are_data_with_views(campaign, tmp_path):
    cfg, _ = campaign
    result = benchfit.load_campaign(cfg).run()
    assert isinstance(result.damper_off, benchfit.DamperOffResult)
    assert set(result.damper_off.fits()) == {"resonance", "ringdown", "drive_linearity", "common_mode_fit"}
    again = benchfit.DamperOffResult.from_dict(json.loads(json.dumps(result.damper_off.to_dict())))
    assert again.resonance.value("f0_hz") == result.damper_off.resonance.value("f0_hz")
    p = result.fit.params
    assert set(p["d_w_120g_hz"]) == {"value", "stderr", "fixed"} and p["g"]["stderr"] > 0
    text, page = str(result), result._repr_html_()
    assert "determined by the data" in text and "45 g" in text
    assert page.startswith("<table>") and "mu N" in page
    assert "<pre>[[Model]]" in result.fit._repr_html_()
    page = result.report(tmp_path / "rep")
    assert (page / "report.html").is_file() and (page / "figures" / "response_curves.png").is_file()
    assert "Determination" in (page / "report.md").read_text()


def test_load_campaign_errors_are_the_projects(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("schema_version: 1\ncampaign: {name: x}\nbogus: 1\n")
    with pytest.raises(benchfit.ConfigError, match="bogus"):
        benchfit.load_campaign(bad)


def test_fit_report_golden():
    """The wording and layout of fit_report() on a fixed synthetic campaign."""
    from benchfit.fits.damper import fit_damper

    fit = benchfit.DamperFit.from_dict(json.loads(json.dumps(fit_damper(campaigns.campaign(seed=1)).to_dict())))
    golden = Path(__file__).parent / "golden" / "fit_report.txt"
    text = _rounded(fit.fit_report())
    assert text == golden.read_text()


def _rounded(text):
    """The report with every number to 3 significant digits (last-digit noise across machines aside)."""
    import re

    return re.sub(r"[-+]?\d+\.\d+(?:e[-+]?\d+)?", lambda m: f"{float(m.group()):.3g}", text) + "\n"
