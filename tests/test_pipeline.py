"""The campaign pipeline: config validation, run directories, reuse, report, predict."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from benchfit.cli import main
from benchfit.config import json_schema, load_config, markdown_reference
from benchfit.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "bench_configs" / "example_106mhz.yaml"


def _run_cli(*args):
    return subprocess.run([sys.executable, "-m", "benchfit.cli", *args], capture_output=True, text=True, check=False)


def test_run_produces_the_run_directory_and_contract(campaign, tmp_path):
    cfg, _ = campaign
    assert main(["run", str(cfg), "--quiet"]) == 0
    run = tmp_path / "runs" / "camp" / "run-001"
    for name in ("manifest.json", "fit.json", "projection.csv", "report.html", "report.md", "run.log",
                 "calibration.json", "config.yaml", "figures/response_curves.png", "figures/cavity_cav1.png"):
        assert (run / name).exists(), name
    assert not list((run / "figures").glob("*.svg"))  # SVG only when configured
    mic = pd.read_csv(run / "microphonics.csv")  # one row per record, scalar columns only
    assert len(mic) == 4 and "non_gaussian" in mic and not {"spectrogram", "gaussianity", "peaks"} & set(mic)
    fit = json.loads((run / "fit.json").read_text())
    for key in ("xi1", "xi2", "eps", "p", "gain_hz_per_v", "omega1", "A1"):
        assert set(fit[key]) >= {"value", "stderr", "fixed"}, key
    assert [w["weight_g"] for w in fit["weights"]] == [120.0, 85.0, 60.0]
    for key in ("mu_n", "mu", "plateau_hz", "slip_onset_drive_v", "instability_drive_v"):
        assert set(fit["weights"][0][key]) >= {"value", "stderr", "fixed"}
    proj = pd.read_csv(run / "projection.csv")
    assert list(proj.columns[:11]) == ["weight_g", "margin", "max_detuning_hz", "max_detuning_hz_lo",
                                       "max_detuning_hz_hi", "reduction_pct", "slip_onset_drive_v",
                                       "instability_drive_v", "loaded_bandwidth_hz", "loaded_q", "forward_power_w"]
    manifest = json.loads((run / "manifest.json").read_text())
    assert set(manifest["inputs"]) >= {"calibration", "resonance", "damper_60g", "truth"}
    assert all(len(v["sha256"]) == 64 for v in manifest["inputs"].values())
    assert manifest["versions"]["numpy"] and manifest["stages"]["analysis"]["status"] == "computed"
    # golden: the report's sections (the fast report: no simulated master curve or elliptical path)
    headings = [ln[3:] for ln in (run / "report.md").read_text().splitlines() if ln.startswith("## ")]
    assert headings == (ROOT / "tests" / "golden" / "report_sections_fast.txt").read_text().splitlines()
    page = (run / "report.html").read_text()
    assert "data:image/png;base64," in page and "src='http" not in page
    assert "next to the truth" in page


def test_fit_recovers_the_example_truth(campaign, tmp_path):
    cfg, _ = campaign
    assert main(["run", str(cfg), "--quiet"]) == 0
    fit = json.loads((tmp_path / "runs" / "camp" / "run-001" / "fit.json").read_text())
    truth = json.loads((tmp_path / "example_106mhz" / "truth.json").read_text())
    assert fit["xi1"]["value"] == pytest.approx(truth["parameters"]["xi1"], rel=0.03)
    tw = {r["weight_g"]: r for r in truth["weights"]}
    for w in fit["weights"]:
        assert w["mu_n"]["value"] == pytest.approx(tw[w["weight_g"]]["mu_n"], rel=0.12)


def test_rerun_unchanged_recomputes_nothing_and_changes_reuse_stages(campaign, tmp_path, capsys):
    cfg, edit = campaign
    assert main(["run", str(cfg), "--quiet"]) == 0
    run1 = tmp_path / "runs" / "camp" / "run-001"
    stamp = (run1 / "fit.json").stat().st_mtime_ns
    assert main(["run", str(cfg)]) == 0
    assert "up to date, nothing recomputed" in capsys.readouterr().err
    assert not (tmp_path / "runs" / "camp" / "run-002").exists()
    assert (run1 / "fit.json").stat().st_mtime_ns == stamp
    edit("candidates_g: [45, 60, 85, 120]", "candidates_g: [45, 50]")
    assert main(["run", str(cfg), "--quiet"]) == 0
    m2 = json.loads((tmp_path / "runs" / "camp" / "run-002" / "manifest.json").read_text())
    assert m2["stages"]["analysis"]["status"] == "reused from run-001"
    assert m2["stages"]["project"]["status"] == "computed"
    assert len(pd.read_csv(tmp_path / "runs" / "camp" / "run-002" / "projection.csv")) == 4
    assert (run1 / "fit.json").stat().st_mtime_ns == stamp  # the earlier run is untouched


@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ("  bench_loaded_q: 3000", "  bench_loded_q: 3000", "cavity.bench_loded_q (line 17): unknown key "
                                                             "'bench_loded_q'; did you mean 'bench_loaded_q'?"),
        ("example_106mhz/damper_on_85g.tsv", "example_106mhz/damper_on_58g.tsv", "dampers.sweeps[1].file: file not found"),
        ("{drive_v: source_V, reading_v: line_Vrms, freq_hz: peak_freq_Hz}\n      units: {reading_v: Vrms}\n    - weight_g: 85",
         "{drive_v: source_volts, reading_v: line_Vrms, freq_hz: peak_freq_Hz}\n      units: {reading_v: Vrms}\n"
         "    - weight_g: 85", "missing column 'source_volts'"),
        ("    - weight_g: 60", "    - weight_g: -60", "dampers.sweeps[2].weight_g (line"),
        ("units: {detector_v: mV}", "units: {detector_v: uV}", "calibration.record.units.detector_v: unknown unit 'uV'"),
        ("schema_version: 1", "schema_version: 7", "schema_version (line"),
        ("  f_r_hz: 106.0e6", "  f_r_hz: [106", "YAML syntax error"),
        ("  margins: [0.1, 0.3]", "  margins: [0.1, -0.3]", "projection.margins"),
        ("      sample_rate_hz: 1000\n", "", "microphonics.records[0]: give a time_s column or sample_rate_hz"),
    ],
)
def test_config_mistakes_one_line_exit_2_earlier_runs_untouched(campaign, finished_example_run, tmp_path, capsys,
                                                              old, new, needle):
    # in this process (the command's own entry, main): the same handling as a shell's, without an interpreter's
    # start-up per case; test_a_config_mistake_from_the_shell runs one through a real process
    cfg, edit = campaign
    shutil.copytree(finished_example_run, tmp_path / "runs" / "camp" / "run-001")  # an earlier run of this campaign
    before = sorted(p.name for p in (tmp_path / "runs" / "camp").iterdir())
    edit(old, new)
    capsys.readouterr()
    assert main(["run", str(cfg)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0], lines[0]
    assert str(cfg) in lines[0] or "camp.yaml" in lines[0] or "damper_on" in lines[0]
    assert "Traceback" not in err
    assert sorted(p.name for p in (tmp_path / "runs" / "camp").iterdir()) == before
    assert main(["validate", str(cfg)]) == 2 and needle in capsys.readouterr().err


def test_a_config_mistake_from_the_shell_is_one_line_exit_2(campaign, tmp_path):
    """The parametrised mistakes above, once through a real interpreter: its exit code and all it prints."""
    cfg, edit = campaign
    edit("  bench_loaded_q: 3000", "  bench_loded_q: 3000")
    for command in ("run", "validate"):
        proc = _run_cli(command, str(cfg))
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "unknown key 'bench_loded_q'" in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "runs").exists()


def test_a_config_mistake_on_a_fresh_machine_compiles_nothing_and_prints_one_line(campaign, monkeypatch, capsys):
    """Where no kernel is compiled yet (a fresh machine), a mistaken config is still one line: the compile note
    (and the compile) wait for a config that loads; a config that loads gets the note first."""
    from benchfit.simulate import fast, forced, forced2d, jenkins2d

    cfg, edit = campaign
    for module in (fast, forced, forced2d, jenkins2d):
        monkeypatch.setattr(module, "needs_compiling", lambda: True)
    started = []
    monkeypatch.setattr("benchfit.simulate.compile_ahead.start", started.append)
    monkeypatch.setattr("benchfit.cli.campaign_cmd.run", lambda args: 0)  # the note is all this test looks at
    assert main(["run", str(cfg)]) == 0
    assert "compiling the simulator once" in capsys.readouterr().err and started
    started.clear()
    edit("  bench_loaded_q: 3000", "  bench_loded_q: 3000")
    monkeypatch.undo()
    for module in (fast, forced, forced2d, jenkins2d):
        monkeypatch.setattr(module, "needs_compiling", lambda: True)
    monkeypatch.setattr("benchfit.simulate.compile_ahead.start", started.append)
    assert main(["run", str(cfg)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "unknown key 'bench_loded_q'" in lines[0], lines
    assert not started


def test_negative_weight_message_says_what_was_expected(campaign):
    cfg, edit = campaign
    edit("    - weight_g: 60", "    - weight_g: -60")
    with pytest.raises(ConfigError, match=r"expected a number from 1 to 10000 \(in g\), got -60"):
        load_config(cfg)


def test_several_configs_each_reported(campaign, tmp_path):
    cfg, _ = campaign
    bad = tmp_path / "bad.yaml"
    bad.write_text("schema_version: 1\ncampaign: {name: x}\n")
    proc = _run_cli("run", str(bad), str(cfg), "--quiet")
    assert proc.returncode == 2
    assert "bad.yaml" in proc.stderr
    assert (tmp_path / "runs" / "camp" / "run-001" / "report.html").exists()


def test_validate_ok(campaign, capsys):
    cfg, _ = campaign
    assert main(["validate", str(cfg)]) == 0
    assert "valid (14 files" in capsys.readouterr().out


def test_notes_are_escaped_in_html(campaign, tmp_path):
    cfg, edit = campaign
    edit('notes: "Made by benchfit synth', 'notes: "<script>alert(1)</script> Made by benchfit synth')
    assert main(["run", str(cfg), "--quiet"]) == 0
    page = (tmp_path / "runs" / "camp" / "run-001" / "report.html").read_text()
    assert "<script>" not in page and "&lt;script&gt;" in page


def test_predict_from_run_dir(campaign, tmp_path, capsys):
    cfg, edit = campaign
    assert main(["run", str(cfg), "--quiet"]) == 0
    capsys.readouterr()
    run = tmp_path / "runs" / "camp" / "run-001"
    assert main(["predict", str(run), "--weights", "45", "60", "--margin", "0.1", "0.3", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["weight_g"], r["margin"]) for r in rows] == [(45, 0.1), (45, 0.3), (60, 0.1), (60, 0.3)]
    proj = pd.read_csv(run / "projection.csv")
    ref = proj[(proj.weight_g == 45) & (proj.margin == 0.1)].iloc[0]
    assert rows[0]["max_detuning_hz"] == pytest.approx(ref["max_detuning_hz"], rel=1e-9)
    # the run's own settings are used even after the config file changes
    cfg.write_text(cfg.read_text().replace("r_over_q_ohm: 472.0", "r_over_q_ohm: 900.0"))
    assert main(["predict", str(run), "--weights", "45", "--margin", "0.1", "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again[0]["forward_power_w"] == pytest.approx(rows[0]["forward_power_w"], rel=1e-12)
    proc = _run_cli("predict", str(tmp_path), "--weights", "45")
    assert proc.returncode == 2 and "not a finished benchfit run directory" in proc.stderr


def test_schema_and_docs_are_current(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["properties"]["schema_version"]["type"] == "integer"
    assert "bench_loaded_q" in schema["properties"]["cavity"]["properties"]
    assert schema == json_schema()
    assert (ROOT / "docs" / "config.md").read_text() == markdown_reference() + "\n"


def test_example_config_is_valid_yaml_and_loads():
    raw = yaml.safe_load(EXAMPLE.read_text())
    assert raw["schema_version"] == 1
    cfg = load_config(EXAMPLE)
    assert cfg.weights_g == (120.0, 85.0, 60.0)


def test_interrupted_run_leaves_nothing_that_looks_complete(campaign, tmp_path, monkeypatch):
    import benchfit.runner as runner

    cfg, edit = campaign
    assert main(["run", str(cfg), "--quiet"]) == 0
    edit("candidates_g: [45, 60, 85, 120]", "candidates_g: [45]")

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "_stage_report", boom)
    assert main(["run", str(cfg), "--quiet"]) == 130
    base = tmp_path / "runs" / "camp"
    assert sorted(p.name for p in base.iterdir()) == ["run-001"]  # no run-002, no temporary directory
    assert (base / "run-001" / "report.html").is_file()


def test_svg_figures_when_configured(campaign, tmp_path):
    cfg, edit = campaign
    edit("simulate_master_curve: false", "simulate_master_curve: false\n  formats: [png, svg]")
    assert main(["run", str(cfg), "--quiet"]) == 0
    figs = tmp_path / "runs" / "camp" / "run-001" / "figures"
    assert (figs / "response_curves.svg").is_file() and (figs / "response_curves.png").is_file()
