"""A linac's string of cavities (issue 27, item 7): benchfit synth --online-records N, and the operation stage's
per-record jobs refusing what does not fit (tests/test_workflow.py runs them under Snakemake)."""

import json

import pytest

from benchfit.cli import main
from benchfit.synth.campaign import ONLINE_RECORDS, online_sigmas


def test_the_string_of_records_is_seeded_about_one_hertz_and_the_default_is_the_examples():
    assert online_sigmas(4) == ONLINE_RECORDS
    many = online_sigmas(40, seed=3)
    assert [n for n, _ in many] == [f"cav{k}" for k in range(1, 40)] and many == online_sigmas(40, seed=3)
    sig = [s for _, s in many]
    assert 0.8 < sorted(sig)[len(sig) // 2] < 1.25 and min(sig) > 0.3 and max(sig) < 3.5


def test_synth_writes_a_campaign_of_n_online_records_that_validates(tmp_path, capsys):
    cfg = tmp_path / "string.yaml"
    assert main(["synth", "--out", str(tmp_path / "data"), "--config", str(cfg), "--online-records", "6",
                 "--seed", "3"]) == 0
    text = cfg.read_text()
    assert [f"cav{k}" for k in range(1, 7)] == [line.split(":")[1].strip() for line in text.splitlines()
                                                if line.strip().startswith("- name: cav")]
    assert "\noperation:" in text  # the what-if per record
    truth = json.loads((tmp_path / "data" / "online_truth.json").read_text())
    assert list(truth) == [f"cav{k}" for k in range(1, 7)] and truth["cav6"]["slip_fraction"] > 0
    capsys.readouterr()
    assert main(["validate", str(cfg)]) == 0
    with pytest.raises(SystemExit) as err:
        main(["synth", "--out", str(tmp_path / "d2"), "--online-records", "1"])
    assert err.value.code == 2


def test_the_per_record_stage_needs_a_known_record(tmp_path, capsys):
    from pathlib import Path

    cfg = Path(__file__).resolve().parents[1] / "bench_configs" / "example_106mhz.yaml"
    assert main(["stage", "operation-record", str(cfg), "--dir", str(tmp_path / "w")]) == 2
    assert "--record NAME goes with stage record or operation-record" in capsys.readouterr().err
    assert main(["stage", "operation-record", str(cfg), "--dir", str(tmp_path / "w"), "--record", "cav9"]) == 2
    err = capsys.readouterr().err
    assert "no online record named 'cav9'" in err and len(err.strip().splitlines()) == 1
    assert main(["stage", "report", str(cfg), "--dir", str(tmp_path / "w"), "--gather"]) == 2
    assert not (tmp_path / "w").exists()


def test_the_operation_result_is_typed_and_round_trips_its_files(finished_example_run):
    """operation.json (with operation_loop.json) read back as an OperationResult writes the same documents, and its
    rows are operation.csv's table (issue 31: the what-if's result is typed, not a dict indexed by string)."""
    import json

    import pandas as pd

    from benchfit.operation.result import OperationResult

    doc = json.loads((finished_example_run / "operation.json").read_text())
    loop = json.loads((finished_example_run / "operation_loop.json").read_text())
    op = OperationResult.from_dict(doc, loop)
    assert op.installed_weight_g == doc["installed_weight_g"] and op.loop["rows"] == loop["rows"]
    again = op.to_dict()
    assert again.pop("loop") == loop
    assert json.dumps(again) == json.dumps(doc)  # the same keys in the same order: the file would be the same
    table = pd.read_csv(finished_example_run / "operation.csv")
    assert list(op.rows.columns) == list(table.columns) and len(op.rows) == len(table)
    assert op.recommendation is op.decision_common
