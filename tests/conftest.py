"""Shared fixtures: the paper's parameter set (Fig. 4 caption) and a copy of the example campaign."""

import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "bench_configs" / "example_106mhz.yaml"

PAPER = {"eps": 0.073, "p": 0.34, "xi1": 0.0013, "xi2": 0.006}
PAPER_PHYSICAL = {"k1": 1.11e5, "m1": 0.61, "phi_d": 0.31}


@pytest.fixture
def paper():
    return dict(PAPER)


@pytest.fixture
def campaign(tmp_path):
    """A copy of the example campaign with a fast report, and a function to edit its YAML."""
    shutil.copytree(ROOT / "bench_configs" / "example_106mhz", tmp_path / "example_106mhz")
    cfg = tmp_path / "camp.yaml"
    text = EXAMPLE.read_text().replace("simulate_master_curve: true", "simulate_master_curve: false")
    text = text.replace("runs_dir: ../runs", "runs_dir: runs")
    cfg.write_text(text)

    def edit(old, new):
        t = cfg.read_text()
        assert old in t, old
        cfg.write_text(t.replace(old, new))

    return cfg, edit
