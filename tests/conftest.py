"""Shared fixtures: the paper's parameter set (Fig. 4 caption) and a copy of the example campaign.

Exact responses (master curves, fixed-frequency and frequency-sweep tables, the contact comparison's curves)
are cached on disk by their inputs, the solver revision and the version (:mod:`benchfit.simulate.cache`).
The suite runs with its own cache folder, seeded from ``tests/data/exact_cache`` (the curves the
truth-recovery tests need), so that it does not recompute minutes of simulation on every fresh clone and
never writes into the user's cache. A seed that no longer matches (the solver revision or the version
changed) is simply not used: the curves are recomputed, correctly and slower. Refresh it with
``BENCHFIT_CACHE_DIR=/tmp/seed python -m pytest`` and copying ``/tmp/seed/*.npz`` into ``tests/data/exact_cache``.
A caller's own ``BENCHFIT_CACHE_DIR`` is respected.
"""

import os
import shutil
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "bench_configs" / "example_106mhz.yaml"
SEED_CACHE = ROOT / "tests" / "data" / "exact_cache"


def pytest_configure(config):
    if os.environ.get("BENCHFIT_CACHE_DIR"):
        return
    folder = Path(tempfile.mkdtemp(prefix="benchfit-test-cache-"))
    for f in SEED_CACHE.glob("*.npz") if SEED_CACHE.is_dir() else ():
        shutil.copy2(f, folder / f.name)
    os.environ["BENCHFIT_CACHE_DIR"] = str(folder)


def pytest_collection_modifyitems(config, items):
    """With pytest-xdist (``--dist loadgroup``, the project's default), every test that uses the finished example
    run goes to one worker, so that the session fixture is made once; the other tests spread over every worker.
    Those tests, then the ones marked ``long``, run first (xdist hands work out in this order): a minute-long test
    handed out last would keep one worker busy after the other has finished."""
    for item in items:
        if "finished_example_run" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("example"))

    def rank(item):
        if "finished_example_run" in getattr(item, "fixturenames", ()):
            return 0
        if item.get_closest_marker("xdist_group"):  # after the example's, in its worker (the guide: its what-if
            return 1                                # is the finished example's, read back from the cache)
        return 2 if item.get_closest_marker("long") else 3

    items.sort(key=rank)  # stable: the collection's order within each rank


PAPER = {"eps": 0.073, "p": 0.34, "xi1": 0.0013, "xi2": 0.006}
PAPER_PHYSICAL = {"k1": 1.11e5, "m1": 0.61, "phi_d": 0.31}


@pytest.fixture
def paper():
    return dict(PAPER)


def _copy_example(folder, operation=False, contact=False, loop=False):
    """The example campaign in ``folder`` with a fast report; without its operation what-if (a few seconds of
    Monte Carlo) unless ``operation``, without its RF loop (as many again) unless ``loop``, and with the rigid
    contact (no contact comparison) unless ``contact``."""
    shutil.copytree(ROOT / "bench_configs" / "example_106mhz", folder / "example_106mhz")
    cfg = folder / "camp.yaml"
    text = EXAMPLE.read_text().replace("simulate_master_curve: true", "simulate_master_curve: false")
    text = text.replace("runs_dir: ../runs", "runs_dir: runs")
    if not contact:
        assert "  contact: auto" in text, "the example campaign compares the contacts"
        text = text.replace("  contact: auto", "  contact: rigid")
    if not (operation and loop):
        head, sep, _ = text.partition("\nrf:")
        assert sep, "the example campaign has an rf section"
        text = head + "\n"
    if not operation:
        head, sep, _ = text.partition("\noperation:")
        assert sep, "the example campaign has an operation section"
        text = head + "\n"
    cfg.write_text(text)
    return cfg


@pytest.fixture(scope="session")
def finished_example_run(tmp_path_factory):
    """One finished run of the fast example campaign (read-only: copy it before changing anything)."""
    from benchfit.cli import main

    folder = tmp_path_factory.mktemp("finished")
    cfg = _copy_example(folder, operation=True, contact=True, loop=True)
    assert main(["run", str(cfg), "--quiet"]) == 0
    return folder / "runs" / "camp" / "run-001"


@pytest.fixture
def campaign(tmp_path):
    """A copy of the example campaign with a fast report, and a function to edit its YAML."""
    cfg = _copy_example(tmp_path)

    def edit(old, new):
        t = cfg.read_text()
        assert old in t, old
        cfg.write_text(t.replace(old, new))

    return cfg, edit
