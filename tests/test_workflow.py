"""The Snakemake workflow in pipeline/: a dry run, a real run, and the same results as benchfit run."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from benchfit.cli import main

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("snakemake")


def _snakemake(cwd, *extra):
    env = dict(os.environ, PATH=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    return subprocess.run([sys.executable, "-m", "snakemake", "-s", str(ROOT / "pipeline" / "Snakefile"),
                           "--cores", "1", *extra], cwd=cwd, env=env, capture_output=True, text=True, check=False)


@pytest.mark.long
def test_dry_run_then_real_run_match_benchfit_run(tmp_path, monkeypatch):
    (tmp_path / "bench_configs").mkdir()
    shutil.copytree(ROOT / "bench_configs" / "example_106mhz", tmp_path / "bench_configs" / "example_106mhz")
    cfg = tmp_path / "bench_configs" / "example_106mhz.yaml"
    cfg.write_text((ROOT / "bench_configs" / "example_106mhz.yaml").read_text()
                   .replace("simulate_master_curve: true", "simulate_master_curve: false")
                   .replace("  contact: auto", "  contact: rigid")  # the comparison is tested elsewhere
                   # the 2D Monte Carlo and the scales' bisection are tested elsewhere (each search is seeded per
                   # record, weight and dim, so the fan-out cannot change it); one candidate beside the installed one
                   .replace("\noperation:", "\noperation:\n  dims: [1]\n  find_scales: false\n  weights_g: [60]"))
    dry = _snakemake(tmp_path, "-n")
    assert dry.returncode == 0, dry.stderr
    assert "analysis" in dry.stdout + dry.stderr and not (tmp_path / "workflow_runs").exists()
    real = _snakemake(tmp_path)
    assert real.returncode == 0, real.stderr
    out = tmp_path / "workflow_runs" / "example_106mhz"
    assert (out / "report.html").is_file()
    # the reference computes its what-if afresh (the exact curves kept, not the workflow's Monte Carlo results): the
    # comparison is of two computations, one fanned out over processes, not of one read back from the cache
    fresh = tmp_path / "fresh-cache"
    fresh.mkdir()
    for f in Path(os.environ["BENCHFIT_CACHE_DIR"]).glob("*.npz"):
        if not f.name.startswith("operation-"):
            shutil.copy2(f, fresh / f.name)
    monkeypatch.setenv("BENCHFIT_CACHE_DIR", str(fresh))
    assert main(["run", str(cfg), "--out", str(tmp_path / "cmp"), "--quiet"]) == 0
    assert any(fresh.glob("operation-mc-*.npz"))  # it computed (and kept) its own
    ref = tmp_path / "cmp" / "example_106mhz" / "run-001"
    assert json.loads((out / "fit.json").read_text()) == json.loads((ref / "fit.json").read_text())
    assert (out / "projection.csv").read_text() == (ref / "projection.csv").read_text()
    # one rule per online record, gathered by the microphonics rule: the same numbers as one process
    assert sorted(p.name for p in (out / "records").iterdir()) == ["cav1.json", "cav2.json", "cav3.json", "cav4.json"]
    gathered = json.loads((out / "microphonics.json").read_text())
    single = json.loads((ref / "microphonics.json").read_text())
    assert gathered["summary"] == single["summary"]
    assert [r["rms_hz"] for r in gathered["records"]] == [r["rms_hz"] for r in single["records"]]
    # one operation job per record, gathered by the operation rule: the same rows and decisions as one process
    names = ["cav1.json", "cav2.json", "cav3.json", "cav4.json"]
    assert sorted(p.name for p in (out / "operation_records").iterdir()) == names
    assert (out / "operation.csv").read_text() == (ref / "operation.csv").read_text()
    op, op_ref = (json.loads((d / "operation.json").read_text()) for d in (out, ref))
    for key in ("decision_common", "decision_per_record", "margins", "closure", "excitation"):
        assert op[key] == op_ref[key], key
    # the gather refuses a missing part and one made from other settings, naming the record
    part = out / "operation_records" / "cav2.json"
    text = part.read_text()
    part.unlink()
    stage = [sys.executable, "-m", "benchfit.cli", "stage", "operation", str(cfg), "--dir", str(out), "--gather"]
    gone = subprocess.run(stage, capture_output=True, text=True, check=False)
    assert gone.returncode == 2 and "no operation part for record 'cav2'" in gone.stderr
    assert len(gone.stderr.strip().splitlines()) == 1
    doc = json.loads(text)
    doc["fingerprint"] = "0" * 64
    part.write_text(json.dumps(doc))
    stale = subprocess.run(stage, capture_output=True, text=True, check=False)
    assert stale.returncode == 2 and "made from other settings or another fit" in stale.stderr
    part.write_text(text)
    assert (out / "operation.csv").read_text() == (ref / "operation.csv").read_text()  # nothing half written
    again = _snakemake(tmp_path, "-n")
    assert "Nothing to be done" in again.stdout + again.stderr
