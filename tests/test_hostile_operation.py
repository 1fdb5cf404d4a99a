"""Hostile and edge-case input to the operation what-if and the newer features: each case of the catalogue, from a
copy of the example campaign, gives the right result or one line naming the record, file or key with its exit code,
no traceback and nothing left behind."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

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


# -- a finished run is read-only ----------------------------------------------------------------------------------

@pytest.fixture
def run_copy(finished_example_run, tmp_path):
    """A copy of the finished example run beside a copy of its campaign (its config and records), so that the
    inputs can be changed: the copied settings name the copied files."""
    src = finished_example_run.parents[2]
    shutil.copytree(src / "example_106mhz", tmp_path / "example_106mhz")
    shutil.copy2(src / "camp.yaml", tmp_path / "camp.yaml")
    run = tmp_path / "run"
    shutil.copytree(finished_example_run, run)
    for name in ("settings.json", "manifest.json"):
        (run / name).write_text((run / name).read_text().replace(str(src), str(tmp_path)))
    return run


def _operate(run, *extra):
    return main(["operate", str(run), "cav2", "--weights", "45", "--scales", "1", "--dim", "1", "--realisations", "2",
                 "--quiet", *extra])


def test_operate_refuses_a_record_file_changed_since_the_run(run_copy, capsys):
    """Catalogue 3: operate used to read the live file (rms 1.877 with the run's old Gaussianity verdict)."""
    assert _operate(run_copy) == 0
    capsys.readouterr()
    rec = run_copy.parent / "example_106mhz" / "online_cav2.tsv"
    rec.write_text(rec.read_text().replace("\n-0.", "\n-0.1", 50))
    assert _operate(run_copy) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "online_cav2.tsv changed since the run" in err[0] and "read-only" in err[0], err


def test_operate_refuses_a_config_changed_since_the_run(run_copy, capsys):
    """Catalogue 3: with k_v_per_rad 2 in the config operate used to halve the run's detuning (rms 0.398)."""
    cfg = run_copy.parent / "camp.yaml"
    cfg.write_text(cfg.read_text().replace("  k_v_per_rad: 1.0", "  k_v_per_rad: 2.0"))
    assert _operate(run_copy) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "microphonics.k_v_per_rad: 1.0 then, 2.0 now" in err[0], err
    cfg.write_text(cfg.read_text().replace("  k_v_per_rad: 2.0", "  k_v_per_rad: 1.0") + "# a comment\n")
    assert _operate(run_copy) == 0  # the same settings: a comment does not change what the run read


def test_operate_out_is_refused_inside_a_run_and_leaves_nothing(run_copy, tmp_path, capsys):
    """Catalogue 3 and the leftovers: --out RUN/operation.csv overwrote the finished run's table (and the next run
    copied it); --out DIR left DIR.csv.part."""
    before = (run_copy / "operation.csv").read_bytes()
    assert _operate(run_copy, "--out", str(run_copy / "operation.csv")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "read-only" in err[0], err
    assert (run_copy / "operation.csv").read_bytes() == before
    folder = tmp_path / "tables"
    folder.mkdir()
    assert _operate(run_copy, "--out", str(folder)) == 2
    assert "is a directory" in capsys.readouterr().err
    assert list(tmp_path.glob("*.part*")) == [] and list(folder.iterdir()) == []
    assert _operate(run_copy, "--out", str(folder / "op.csv")) == 0
    assert [p.name for p in folder.iterdir()] == ["op.csv"]


@pytest.mark.parametrize("edit", ['"converged": "false"', '"converged": null'])
def test_a_fit_json_whose_verdict_is_not_a_boolean_is_damaged(run_copy, capsys, edit):
    """Catalogue, smaller: ``"converged": "false"`` (a string) used to be read as converged."""
    fit = run_copy / "fit.json"
    fit.write_text(fit.read_text().replace('"converged": true', edit, 1))
    assert _operate(run_copy) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fit.json" in err[0] and "damaged" in err[0], err


def test_nan_in_a_run_file_names_the_file(run_copy, capsys):
    f = run_copy / "damper_fit.json"
    text, n = re.subn(r'("value": )[-0-9.eE+]+', r"\1NaN", f.read_text(), count=1)
    assert n == 1
    f.write_text(text)
    assert main(["predict", str(run_copy), "--weights", "45"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "damper_fit.json" in err[0] and "NaN" in err[0], err


@pytest.mark.parametrize(("args", "words"), [(["--seed", "-1"], "--seed"), (["--seed", str(2**40)], "--seed")])
def test_operate_options_have_the_config_range(run_copy, capsys, args, words):
    with pytest.raises(SystemExit) as exc:
        _operate(run_copy, *args)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and "from 0 to 4294967295" in err[0], err


@pytest.mark.parametrize("dims", ["[3]", "[]", "[true]"])
def test_operation_dims_outside_1_and_2_is_one_line(campaign, capsys, dims):
    """Catalogue, tracebacks: ``operation.dims: [3]`` or ``[]`` crashed in the error message itself."""
    cfg, _ = campaign
    cfg.write_text(cfg.read_text() + f"\noperation:\n  dims: {dims}\n")
    assert main(["validate", str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "operation.dims" in err[0] and "1, 2" in err[0], err


# -- records as they come --------------------------------------------------------------------------------------

def _mic(*records, extra=()):
    return main(["microphonics", *map(str, records), "--sample-rate", "1000", "--k-v-per-rad", "1", "--loaded-q",
                 "5e6", "--f-r", "106e6", "--quiet", *extra])


def test_a_record_too_short_to_resolve_the_mode_says_so(finished_example_run, tmp_path, capsys):
    """Catalogue 5: 100 samples at 1 kHz (10 Hz resolution) reported the Q 87 mode as a 76.6 Hz narrow line."""
    src = finished_example_run.parents[2] / "example_106mhz" / "online_cav1.tsv"
    short = tmp_path / "short.tsv"
    short.write_text("\n".join(src.read_text().splitlines()[:101]) + "\n")
    assert _mic(short, extra=["--json"]) == 0
    [r] = json.loads(capsys.readouterr().out)
    kinds = {p["kind"] for p in r["peaks"]}
    assert "narrow line" not in kinds and kinds <= {"unresolved (record too short)", "broadband mode"}, kinds


def test_a_dead_channel_in_a_survey_is_refused_by_name(tmp_path, capsys):
    """Catalogue 5 and the tracebacks: an all-zero record with --json or --grid (inf in the JSON)."""
    np.save(tmp_path / "dead.npy", np.zeros(4000))
    for extra in (["--json"], ["--grid", "--out", str(tmp_path / "survey")]):
        assert _mic(tmp_path / "dead.npy", extra=extra) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "dead.npy" in err[0] and "dead channel" in err[0], err
    assert not (tmp_path / "survey").exists()


def test_an_hdf5_sample_rate_that_is_a_boolean_is_refused(tmp_path, capsys):
    """Catalogue 5: ``sample_rate_hz = True`` was read as 1 Hz."""
    import h5py

    with h5py.File(tmp_path / "r.h5", "w") as f:
        f.create_dataset("phase", data=_white(seconds=10)).attrs["sample_rate_hz"] = True
    assert main(["microphonics", str(tmp_path / "r.h5"), "--k-v-per-rad", "1", "--loaded-q", "5e6", "--f-r",
                 "106e6", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "r.h5" in err[0] and "sample_rate_hz is True, not a number" in err[0], err


@pytest.mark.parametrize("suffix", [".tsv", ".npy"])
def test_exclude_on_a_record_keeps_its_longest_stretch_unspliced(tmp_path, capsys, suffix):
    """Catalogue 4: ``exclude:`` was ignored on an .npy record and spliced the pieces of a text one."""
    x = _white(seconds=60)
    x[20000:20010] = 0.9  # a glitch: ten saturated samples
    cfg = _one_record_campaign(tmp_path, x, operation=False)
    if suffix == ".npy":
        np.save(tmp_path / "example_106mhz" / "online_cav1.npy", x)
        cfg.write_text(cfg.read_text().replace("online_cav1.tsv\n      columns: {phase_v: 0}",
                                               "online_cav1.npy"))
    cfg.write_text(cfg.read_text().replace("      sample_rate_hz: 1000\n", "      sample_rate_hz: 1000\n"
                                           "      exclude: [{column: phase_v, above: 0.5}]\n"))
    assert main(["validate", str(cfg)]) == 0
    assert "10 excluded" in capsys.readouterr().out
    from benchfit.config import load_config
    from benchfit.stages.analysis import ingest

    t = ingest(load_config(cfg))["record_cav1"]
    assert len(t) == 60000 - 20010  # the samples after the glitch: the longer stretch, not both pieces joined
    np.testing.assert_allclose(t.column("phase_v"), x[20010:], rtol=1e-7)  # the text file keeps 8 digits
    assert t.attrs["kept_stretch"]["left_out_between_exclusions"] == 20000


def test_validate_rejects_what_run_would(tmp_path, capsys):
    """Catalogue, smaller: validate passed an HDF5 record with no sample rate anywhere, and a decimation that
    leaves too few samples."""
    import h5py

    cfg = _one_record_campaign(tmp_path, _white(seconds=1), operation=False)
    cfg.write_text(cfg.read_text().replace("      sample_rate_hz: 1000\n", "      sample_rate_hz: 1000\n"
                                           "      decimate: 100\n"))
    assert main(["validate", str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "online_cav1.tsv" in err[0] and "decimate 100 leaves 10" in err[0], err
    with h5py.File(tmp_path / "example_106mhz" / "r.h5", "w") as f:
        f.create_dataset("phase", data=_white(seconds=10))
    cfg.write_text(cfg.read_text().replace("online_cav1.tsv\n      columns: {phase_v: 0}\n      sample_rate_hz: 1000\n"
                                           "      decimate: 100\n", "r.h5\n"))
    assert main(["validate", str(cfg)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "r.h5" in err[0] and "no sample rate" in err[0], err


# -- processes: no orphaned worker, no deaf parent ------------------------------------------------------------------

def _children(pid):
    """PIDs whose parent is ``pid`` (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _start_pooled_operate(run):
    """``benchfit operate`` on two workers with a Monte Carlo long enough to be caught mid-pool; returns the
    process and its pool's workers once both are running."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "benchfit.cli", "operate", str(run), "--realisations", "5000",
                             "--quiet"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        kids = [k for k in _children(proc.pid) if _alive(k)]
        if len(kids) >= 2:
            time.sleep(1.0)  # the workers are inside their first jobs
            return proc, [k for k in _children(proc.pid) if _alive(k)]
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.2)
    proc.kill()
    raise AssertionError("the operation pool did not start")


def _gone(pids, timeout=15.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not any(_alive(p) for p in pids):
            return True
        time.sleep(0.1)
    return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; PR_SET_PDEATHSIG is Linux's")
def test_sigkill_of_the_parent_takes_its_pool_workers_along(run_copy):
    """Catalogue, leftovers: SIGKILL during the operation stage orphaned both pool workers, blocked forever."""
    proc, workers = _start_pooled_operate(run_copy)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    proc.stderr.close()
    alive = [w for w in workers if _alive(w)]
    try:
        assert _gone(workers), f"workers {alive} outlived their parent"
    finally:
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_while_the_pool_runs_ends_the_command_and_its_workers(run_copy):
    """Catalogue, hang: SIGTERM was ignored while the main process waited on its pool (its exit waited for jobs
    that would not end)."""
    proc, workers = _start_pooled_operate(run_copy)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    try:
        code = proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == 128 + signal.SIGTERM and time.monotonic() - t0 < 20
    with proc.stderr:
        assert "terminated by signal" in proc.stderr.read()
    assert _gone(workers, timeout=5)


# -- bounds that hold ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kappa", ["1e5", "1e8"])
def test_synth_kappa_contact_stops_where_the_solver_is_fast(tmp_path, capsys, kappa):
    """Catalogue: ``synth --kappa-contact 1e5`` was a traceback (a ComputationError), 1e8 never finished; the bound
    is now 1e4, where the elastic contact is the rigid slider to 1e-4 (test_jenkins checks the limit)."""
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--out", str(tmp_path / "d"), "--contact", "elastic", "--kappa-contact", kappa])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--kappa-contact" in err[0] and "10000" in err[0], err
    assert not (tmp_path / "d").exists()


def test_the_elastic_contact_at_its_bound_is_the_rigid_slider():
    """At kappa_contact 1e4 (the largest accepted) the elastic peak response is the rigid one within 2e-4, quickly,
    from the stuck branch to past the stability boundary: nothing is lost by the bound."""
    from benchfit.simulate import peak_over_frequency

    for q in (0.05, 1.0, 1.25):
        t0 = time.perf_counter()
        el = peak_over_frequency(0.073, 0.34, 0.0013, 0.006, q, kappa_contact=1e4).amplitude
        assert time.perf_counter() - t0 < 10
        rigid = peak_over_frequency(0.073, 0.34, 0.0013, 0.006, q).amplitude
        assert el == pytest.approx(rigid, rel=2e-4)


def test_a_computation_error_is_one_line_exit_1(capsys, monkeypatch):
    """Catalogue: a ComputationError (not a BenchfitError) was a traceback outside ``run``."""
    from benchfit.errors import ComputationError
    from benchfit.simulate import sweep

    def fail(*a, **k):
        raise ComputationError("no orbit found")

    monkeypatch.setattr(sweep, "peak_over_frequency", fail)
    monkeypatch.setattr("benchfit.simulate.peak_over_frequency", fail, raising=False)
    code = main(["simulate", "--eps", "0.073", "--p", "0.34", "--xi1", "0.0013", "--xi2", "0.006", "--q", "0.5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "failed: no orbit found" in err[0], err


# -- the contact fit says what it cannot determine -----------------------------------------------------------------

def test_elastic_configured_on_rigid_data_reports_kappa_at_its_bound(tmp_path, capsys):
    """Catalogue, tracebacks: ``fit.contact: elastic`` on the example's own (rigid) data crashed in math.log(None);
    it reports the elastic fit with kappa at its bound, says the data prefer rigid, and is not determined."""
    cfg = _copy_example(tmp_path, contact=True)
    cfg.write_text(cfg.read_text().replace("  contact: auto", "  contact: elastic"))
    assert main(["run", str(cfg), "--quiet"]) == 1
    assert "fit not determined" in capsys.readouterr().out
    fit = json.loads((tmp_path / "runs" / "camp" / "run-001" / "fit.json").read_text())
    assert not fit["converged"] and fit["contact"]["model"] == "elastic"
    assert "prefer the rigid limit" in fit["contact"]["reason"]
    assert fit["kappa_contact"]["determined"] is False and fit["kappa_contact"]["value"] is None
    assert fit["kappa_contact"]["lo95"] > 10  # a lower bound, the only statement the data make
    assert any("kappa_contact" in r for r in fit["determination"]["not_determined"])


class _FakeProfile:
    """A profile chi-square in u = 1 / kappa for contact_profile._kappa_interval, without simulating."""

    def __init__(self, chi2):
        self._chi2, self.done = chi2, {}
        self.curves = type("C", (), {"prefetch": staticmethod(lambda us: None)})()

    def chi2(self, u):
        self.done[u] = self._chi2(u)
        return self.done[u]

    def table(self):
        return sorted(self.done.items())


def test_kappa_at_the_soft_edge_of_the_search_is_not_determined():
    """Catalogue, smaller: kappa at the search's edge was reported ``determined: true``. A profile still falling at
    the softest contact searched (u = 1/1.2) bounds kappa from above; it does not determine it."""
    from types import SimpleNamespace

    from benchfit.fits.contact_curves import U_GRID
    from benchfit.fits.contact_profile import _kappa_interval

    edge = max(U_GRID)
    prof = _FakeProfile(lambda u: 100.0 - 40.0 * u)  # lowest at the softest contact evaluated
    for u in U_GRID:
        prof.chi2(u)
    doc = _kappa_interval(prof, SimpleNamespace(u=edge))
    assert doc["value"] <= 1 / edge  # the softest contact the interval's walk reached
    assert doc["determined"] is False and doc["at_bound"] is True
    # a profile with a minimum inside, rising past 3.84 on both sides, is determined
    prof = _FakeProfile(lambda u: 50.0 + 4000.0 * (u - 0.1) ** 2)
    for u in U_GRID:
        prof.chi2(u)
    doc = _kappa_interval(prof, SimpleNamespace(u=0.1))
    assert doc["determined"] is True and doc["at_bound"] is False
    assert doc["lo95"] < 10 < doc["hi95"]


# -- the survey folder ---------------------------------------------------------------------------------------------

def _survey_records(folder, names, seconds=8.0):
    """Short records with a mode at 81.5 Hz (each its own level), as .npy files named ``names``."""
    folder.mkdir(exist_ok=True)
    paths = []
    for k, name in enumerate(names):
        x = _record_with_mode(seconds=seconds, peak=0.05 * (k + 1), seed=k)
        np.save(folder / name, np.arctan(x / HALF_BW))
        paths.append(folder / name)
    return paths


def _record_with_mode(seconds, peak, seed, fs=1000):
    """Detuning (Hz) with a Q 42 mode at 81.5 Hz of peak density ``peak`` over a white floor."""
    from tests.test_mode_checks import _gaussian_record, _resonance

    mode = _resonance(81.5, 0.012, peak)
    return _gaussian_record(lambda f: 1e-4 + mode(f), np.random.default_rng(seed), seconds, fs)


def test_survey_names_that_collide_on_disk_keep_their_own_figures(tmp_path):
    """Catalogue 5: "p q.npy" and p_q.npy showed one cavity with the other's figures."""
    paths = _survey_records(tmp_path / "rec", ["p q.npy", "p_q.npy"])
    out = tmp_path / "survey"
    assert _mic(*paths, extra=["--grid", "--out", str(out)]) == 0
    pages = sorted(p.name for p in (out / "figures").glob("cavity_*.png"))
    assert len(pages) == 2, pages
    html = (out / "survey.html").read_text()
    for name in ("p q", "p_q"):
        assert f"Cavity {name}" in html


def test_a_second_survey_replaces_the_first_whole(tmp_path, capsys):
    """Catalogue, leftovers: two --grid runs into one --out mixed their files; a smaller survey kept the larger
    one's figures. A folder that is not a survey is refused before any record is read."""
    paths = _survey_records(tmp_path / "rec", [f"c{k}.npy" for k in range(3)])
    out = tmp_path / "survey"
    assert _mic(*paths, extra=["--grid", "--out", str(out)]) == 0
    assert len(list((out / "figures").glob("cavity_*.png"))) == 3
    assert _mic(paths[0], extra=["--grid", "--out", str(out)]) == 0
    assert [p.name for p in (out / "figures").glob("cavity_*.png")] == ["cavity_c0.png"]
    assert json.loads((out / "survey.json").read_text())["worst_first"] == ["c0"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    other = tmp_path / "notes"
    other.mkdir()
    (other / "mine.txt").write_text("keep me")
    capsys.readouterr()
    assert _mic(paths[0], extra=["--grid", "--out", str(other)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a benchfit survey folder" in err[0], err
    assert [p.name for p in other.iterdir()] == ["mine.txt"]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals as on Linux")
def test_sigterm_during_a_survey_leaves_no_partial_folder(tmp_path):
    """Catalogue, leftovers: SIGTERM during ``microphonics --grid`` left a partial survey folder."""
    paths = _survey_records(tmp_path / "rec", [f"c{k:02d}.npy" for k in range(24)], seconds=30.0)
    out = tmp_path / "survey"
    cmd = [sys.executable, "-m", "benchfit.cli", "microphonics", *map(str, paths), "--sample-rate", "1000",
           "--k-v-per-rad", "1", "--loaded-q", "5e6", "--f-r", "106e6", "--quiet", "--grid", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not any(p.name.startswith(".survey.tmp") for p in tmp_path.iterdir()):
        assert proc.poll() is None, proc.stderr.read()
        time.sleep(0.05)
    time.sleep(0.3)  # inside the writing
    proc.send_signal(signal.SIGTERM)
    with proc.stderr:
        assert proc.wait(timeout=30) == 128 + signal.SIGTERM, proc.stderr.read()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec"]


def test_scales_without_1_still_check_the_closure(tmp_path, capsys):
    """Catalogue, smaller: ``scales: [5]`` skipped the closure without a word ("holds for 0 of 0")."""
    x = np.arctan(_record_with_mode(seconds=60, peak=0.17, seed=3) / HALF_BW)
    cfg = _one_record_campaign(tmp_path, x)
    cfg.write_text(cfg.read_text().replace("  scales: [1]\n", "  scales: [5]\n"))
    assert main(["run", str(cfg), "--quiet"]) == 0
    doc = json.loads((tmp_path / "runs" / "camp" / "run-001" / "operation.json").read_text())
    assert [c["record"] for c in doc["closure"]] == ["cav1"] and doc["closure"][0]["within"]
    assert sorted({r["scale"] for r in doc["rows"]}) == [1.0, 2.0, 5.0]


def test_a_stage_before_its_inputs_writes_nothing(campaign, tmp_path, capsys):
    """Catalogue, leftovers: ``stage operation`` before the analysis created its folder and log before its error."""
    cfg, _ = campaign
    d = tmp_path / "work"
    assert main(["stage", "operation", str(cfg), "--dir", str(d)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'analysis' has not run here" in err[0], err
    assert not d.exists()


def test_a_decimation_longer_than_the_record_is_one_line(tmp_path, capsys):
    """Catalogue, tracebacks: ``microphonics --decimate 1000`` on a short record."""
    np.save(tmp_path / "short.npy", _white(seconds=10))
    assert _mic(tmp_path / "short.npy", extra=["--decimate", "1000"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "short.npy" in err[0] and "leaves 10" in err[0], err


def test_an_all_zero_record_against_a_run_is_one_line(finished_example_run, tmp_path, capsys):
    """Catalogue, tracebacks: an all-zero record with --run --json (inf in the JSON)."""
    np.save(tmp_path / "zero.npy", np.zeros(20000))
    assert _mic(tmp_path / "zero.npy", extra=["--run", str(finished_example_run), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "zero.npy" in err[0] and "dead channel" in err[0], err
    assert capsys.readouterr().out == ""
