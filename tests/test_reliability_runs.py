"""Killed and simultaneous runs: nothing left behind, nothing lost (catalogue items 3 and 4)."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest


def _default_sigint():
    # a suite started in the background by a non-interactive shell inherits SIGINT ignored, and Python then
    # installs no KeyboardInterrupt handler in the run: restore what a user's terminal gives the run
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(cfg, *extra):
    return subprocess.Popen([sys.executable, "-m", "benchfit.cli", "run", str(cfg), "--quiet", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)


def _wait_for_tmp(base, proc, timeout=60.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if base.is_dir() and any(base.glob(".run-*.tmp-*")):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.01)
    return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_terminated_run_leaves_no_debris(campaign, tmp_path, sig):
    cfg, _ = campaign
    base = tmp_path / "runs" / "camp"
    proc = _start(cfg)
    assert _wait_for_tmp(base, proc), proc.communicate()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0, err
    assert "Traceback" not in err
    assert list(base.iterdir()) == []


def test_killed_run_debris_is_swept_by_the_next_run(campaign, tmp_path):
    cfg, _ = campaign
    base = tmp_path / "runs" / "camp"
    proc = _start(cfg)
    assert _wait_for_tmp(base, proc)
    proc.kill()  # SIGKILL: no handler runs
    proc.communicate(timeout=60)
    assert any(base.glob(".run-*.tmp-*"))
    done = subprocess.run([sys.executable, "-m", "benchfit.cli", "run", str(cfg), "--quiet"], capture_output=True,
                          text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in base.iterdir()) == ["run-001"]


def test_two_simultaneous_runs_both_land(campaign, tmp_path):
    cfg, _ = campaign
    first = _start(cfg, "--force")
    time.sleep(0.05)
    second = _start(cfg, "--force")
    outs = [p.communicate(timeout=120) for p in (first, second)]
    assert [p.returncode for p in (first, second)] == [0, 0], outs
    base = tmp_path / "runs" / "camp"
    assert sorted(p.name for p in base.iterdir()) == ["run-001", "run-002"]
    for name in ("run-001", "run-002"):
        assert json.loads((base / name / "manifest.json").read_text())["run"] == name
    printed = sorted(o[0].split()[0] for o in outs)
    assert printed == [str(base / "run-001"), str(base / "run-002")]


def test_live_temporary_directory_is_not_swept(tmp_path):
    from benchfit.runner import sweep_debris

    live = tmp_path / f".run-001.tmp-{os.getppid()}"
    dead = tmp_path / ".run-002.tmp-999999999"
    live.mkdir()
    dead.mkdir()
    assert sweep_debris(tmp_path) == [dead]
    assert live.is_dir() and not dead.exists()
