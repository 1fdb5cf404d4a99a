"""The RF loop in the campaign: its config checked against the cavity (one line, exit 2), its outputs on the example
(the output contract, the decision in an operator's units, the report), and ``benchfit operate --loop``."""

import json

import pandas as pd
import pytest

from benchfit.cli import main
from benchfit.operation.loop import LOOP_COLUMNS
from tests.conftest import _copy_example

CONTRACT = ("record", "weight_g", "dim", "loaded_q", "amplitude_error_rms", "phase_error_rms_deg",
            "forward_power_mean_w", "forward_power_p999_w", "forward_power_max_w", "saturation_fraction",
            "lock_losses_per_hour", "lock_losses_per_hour_lo", "lock_losses_per_hour_hi")


@pytest.fixture
def rf_campaign(tmp_path):
    cfg = _copy_example(tmp_path, operation=True, loop=True)

    def edit(old, new):
        t = cfg.read_text()
        assert old in t, old
        cfg.write_text(t.replace(old, new))

    return cfg, edit


@pytest.mark.parametrize(("old", "new", "key", "words"), [
    ("  amplifier_max_w: 300 ", "  kp: -5\n  amplifier_max_w: 300 ", "rf.kp", "from 0 to"),
    ("  amplifier_max_w: 300 ", "  loop_delay_s: 0.02\n  amplifier_max_w: 300 ", "rf.loop_delay_s", "1000 loop samples"),
    ("  amplifier_max_w: 300 ", "  amplifier_max_w: 5 ", "rf.amplifier_max_w", "dissipation"),
    ("  amplifier_max_w: 300 ", "  loaded_q_range: [1.0e6, 1.0e9]\n  amplifier_max_w: 300 ", "rf.loaded_q_range",
     "Q0"),
    ("  amplifier_max_w: 300 ", "  loaded_q_range: [1.0e6]\n  amplifier_max_w: 300 ", "rf.loaded_q_range",
     "[low, high]"),
    ("  amplifier_max_w: 300 ", "  kp: 20000\n  amplifier_max_w: 300 ", "rf.kp", "unstable"),
    ("  amplifier_max_w: 300 ", "  realisations_: 3\n  amplifier_max_w: 300 ", "rf.realisations_", "unknown key"),
])
def test_bad_rf_settings_are_one_line_exit_2(rf_campaign, capsys, old, new, key, words):
    cfg, edit = rf_campaign
    edit(old, new)
    assert main(["validate", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert str(cfg) in err and key in err and words in err, err
    assert "(line " in err


def test_rf_without_operation_is_refused(tmp_path, capsys):
    cfg = _copy_example(tmp_path, operation=False)
    cfg.write_text(cfg.read_text() + "\nrf:\n  amplifier_max_w: 300\n")
    assert main(["validate", str(cfg)]) == 2
    assert "rf: needs an operation section" in capsys.readouterr().err


def test_example_loop_outputs_keep_the_contract(finished_example_run):
    df = pd.read_csv(finished_example_run / "operation_loop.csv")
    assert tuple(df.columns[: len(CONTRACT)]) == CONTRACT and tuple(df.columns) == LOOP_COLUMNS
    assert df[list(CONTRACT[3:])].notna().all().all()
    assert (df["lock_losses_per_hour_lo"] <= df["lock_losses_per_hour"]).all()
    assert (df["lock_losses_per_hour"] <= df["lock_losses_per_hour_hi"]).all()
    doc = json.loads((finished_example_run / "operation_loop.json").read_text())
    assert doc["settings"]["amplifier_max_w"] == 300 and doc["settings"]["kp"] == 100
    for per in doc["per_record"].values():
        for v in per.values():
            assert {"best_loaded_q", "amplifier_power_needed_w", "power_needed_by_margin", "stuck"} <= set(v)
    # operation.json stays the Monte Carlo's alone
    assert "loop" not in json.loads((finished_example_run / "operation.json").read_text())


def test_lighter_stuck_dampers_need_less_amplifier_than_todays(finished_example_run):
    """Where a lighter candidate stays stuck, its narrower design bandwidth (higher Q_L) needs less amplifier power
    than the installed damper's; the report says how much."""
    doc = json.loads((finished_example_run / "operation_loop.json").read_text())
    installed = f"{doc['installed_weight_g']:g}"
    compared = 0
    for name, per in doc["per_record"].items():
        today = per[installed]
        for w, v in per.items():
            if float(w) < float(installed) and v["stuck"] and today["stuck"]:
                for m, p in v["power_needed_by_margin"].items():
                    assert p is not None and p < today["power_needed_by_margin"][m], (name, w, m)
                    compared += 1
        for d in doc["decision_per_record"][name].values():
            if d["weight_g"] is not None and d["weight_g"] != float(installed):
                assert d["saving_vs_installed_w"] > 0 and "less than today's" in d["summary"]
    assert compared >= 3
    html = (finished_example_run / "report.html").read_text()
    assert "Amplifier power needed, per damper" in html and "less than today" in html
    assert html.index("Amplifier power needed, per damper") < html.index("Campaign</h2>")


def test_result_operation_loop_is_the_csv(finished_example_run):
    from benchfit.operation.result import OperationResult
    from benchfit.results import CampaignResult

    doc = json.loads((finished_example_run / "operation.json").read_text())
    loop = json.loads((finished_example_run / "operation_loop.json").read_text())
    res = CampaignResult(config=None, tables={}, operation=OperationResult.from_dict(doc, loop))
    csv = pd.read_csv(finished_example_run / "operation_loop.csv")
    assert list(res.operation_loop.columns) == list(csv.columns)
    assert len(res.operation_loop) == len(csv)
    assert CampaignResult(config=None, tables={}, operation=OperationResult.from_dict(doc)).operation_loop is None


def test_operate_loop_from_a_finished_run(finished_example_run, capsys):
    args = ["operate", str(finished_example_run), "cav1", "--weights", "60", "--dim", "1", "--scales", "1",
            "--realisations", "2", "--quiet"]
    assert main(args + ["--loop", "--loop-realisations", "1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = doc["loop"]["rows"]
    assert {r["weight_g"] for r in rows} == {60.0, 120.0} and all(r["record"] == "cav1" for r in rows)
    assert doc["loop"]["settings"]["realisations"] == 1
    assert main(args + ["--loop", "--amplifier-max-w", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "rf.amplifier_max_w" in err and "dissipation" in err
    assert main(args + ["--amplifier-max-w", "400"]) == 2
    assert "go with --loop" in capsys.readouterr().err


def test_the_regime_reads_the_what_if_where_there_is_one(finished_example_run):
    """The bench curve places cav4 in stick from its peak alone; the what-if's installed damper slips there: the
    report's online table and summary say so, and the run log names it."""
    from benchfit.operation.regime import whatif_regimes
    from benchfit.operation.result import OperationResult

    doc = json.loads((finished_example_run / "operation.json").read_text())
    regimes = whatif_regimes(OperationResult.from_dict(doc))
    assert regimes["cav4"].startswith("slips") and regimes["cav1"].startswith("stick")
    html = (finished_example_run / "report.html").read_text()
    assert "slips in cav4" in html
    assert "installed damper under the measured excitation: cav4: slips" in (finished_example_run / "run.log").read_text()


def test_no_record_with_the_mode_runs_the_loop_on_nothing_and_says_so(tmp_path, capsys):
    from tests.test_hostile_operation import _one_record_campaign, _white

    cfg = _one_record_campaign(tmp_path, _white())
    cfg.write_text(cfg.read_text() + "\nrf:\n  amplifier_max_w: 300\n  realisations: 1\n")
    assert main(["run", str(cfg), "--quiet"]) == 1
    run = tmp_path / "runs" / "camp" / "run-001"
    df = pd.read_csv(run / "operation_loop.csv")
    assert df.empty and tuple(df.columns) == LOOP_COLUMNS
    assert json.loads((run / "operation_loop.json").read_text())["per_record"] == {}
    assert "not run: no record" in (run / "report.html").read_text()
