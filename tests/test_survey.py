"""Online records at linac scale: a 40-cavity survey, non-Gaussian flags, narrow lines, the formats LLRF
systems save (npy, npz, HDF5) and their bad files."""

import json

import h5py
import numpy as np
import pandas as pd
import pytest

from benchfit.calibration.detuning import phase_error_rad
from benchfit.cli import main
from benchfit.microphonics.gaussianity import gaussianity
from benchfit.synth.online import detuning_record

MIC = ["--k-v-per-rad", "1", "--loaded-q", "5e6", "--f-r", "106e6"]


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    """`benchfit synth --survey 40`: forty records with their truth."""
    out = tmp_path_factory.mktemp("survey")
    assert main(["synth", "--out", str(out), "--survey", "40", "--seed", "11"]) == 0
    truth = json.loads((out / "survey_truth.json").read_text())
    files = {n: out / t["file"] for n, t in truth["records"].items()}
    assert len(files) == 40 and sum(f.suffix == ".h5" for f in files.values()) == 4
    return out, files, truth


def _json(argv, capsys):
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, json.loads(cap.out) if cap.out.strip().startswith("[") else cap


def test_survey_flags_exactly_the_records_made_non_gaussian(survey, capsys):
    out, files, truth = survey
    code, recs = _json(["microphonics", *sorted(files.values()), "--sample-rate", "1000", *MIC, "--quiet", "--json"],
                       capsys)
    assert code == 0 and len(recs) == 40
    flagged = {r["name"] for r in recs if r["gaussianity"]["non_gaussian"]}
    made = {n for n, t in truth["records"].items() if t["non_gaussian"]}
    assert flagged == made, (sorted(flagged - made), sorted(made - flagged))
    by = {r["name"]: r for r in recs}
    for name, t in truth["records"].items():
        if t["kind"] in ("narrow line", "strong line"):  # the pump line is found and named as such
            assert any(abs(p["freq_hz"] - 60.0) < 0.2 and p["kind"] == "narrow line" for p in by[name]["peaks"]), name
        near_mode = [p for p in by[name]["peaks"] if abs(p["freq_hz"] - truth["mode_hz"]) < 1.0]
        assert near_mode, name
    # worst first: the peak detuning decreases down the list (no bench curve given)
    peaks = [r["peak_hz"] for r in recs]
    assert peaks == sorted(peaks, reverse=True)


def test_survey_grid_pages_and_report(survey, tmp_path, capsys):
    out, files, truth = survey
    some = sorted(files.values())[:10]
    dest = tmp_path / "view"
    assert main(["microphonics", *map(str, some), "--sample-rate", "1000", *MIC, "--mode-hz", "81.5", "--grid",
                 "--out", str(dest), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "non-Gaussian:" in text and "survey written to" in text
    table = pd.read_csv(dest / "survey.csv")
    assert len(table) == 10 and list(table.columns[:6]) == ["cavity", "rms_hz", "sigma_hz", "p99_hz", "peak_hz",
                                                             "dominant_peaks"]
    figs = sorted(p.name for p in (dest / "figures").iterdir())
    assert figs.count("survey_grid_01.png") == 1 and "survey_grid_02.png" in figs  # eight cavities a page
    assert sum(f.startswith("cavity_") for f in figs) == 10
    page = (dest / "survey.html").read_text()
    assert "Survey: every cavity, worst first" in page and page.count("<h2>Cavity ") == 10
    assert "data:image/png;base64," in page
    doc = json.loads((dest / "survey.json").read_text())
    assert doc["worst_first"] == table["cavity"].tolist()


def test_gaussian_records_are_not_flagged_over_seeds():
    """No false alarm: 24 Gaussian records (three seeds, eight each) with the narrow-band mode."""
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        for _ in range(8):
            x = detuning_record(rng.uniform(0.5, 2.0), 81.5, 1000.0, 40.0, rng)
            g = gaussianity(x)
            assert not g["non_gaussian"], g["reasons"]


def _formats(tmp_path, volts, fs):
    tsv = tmp_path / "rec.tsv"
    tsv.write_text("# phase_V\n" + "\n".join(f"{v:.17g}" for v in volts) + "\n")
    npy = tmp_path / "rec.npy"
    np.save(npy, volts)
    npz = tmp_path / "rec2.npz"
    np.savez(npz, other=np.zeros(3), phase=volts)
    h5 = tmp_path / "rec3.h5"
    with h5py.File(h5, "w") as f:
        ds = f.create_group("llrf").create_dataset("phase", data=volts)
        ds.attrs["sample_rate_hz"] = fs
        f.create_dataset("other", data=np.zeros(4))
    return tsv, npy, npz, h5


def test_hdf5_npy_npz_give_the_numbers_of_text(tmp_path, capsys):
    rng = np.random.default_rng(4)
    fs = 1000.0
    volts = phase_error_rad(detuning_record(1.2, 81.5, fs, 20.0, rng), 5e6, 106e6)
    tsv, npy, npz, h5 = _formats(tmp_path, volts, fs)
    results = []
    for argv in ([tsv, "--sample-rate", "1000"], [npy, "--sample-rate", "1000"],
                 [npz, "--sample-rate", "1000", "--dataset", "phase"], [h5, "--dataset", "llrf/phase"]):
        code, recs = _json(["microphonics", *argv, *MIC, "--json", "--quiet"], capsys)
        assert code == 0
        results.append(recs[0])
    keys = ("rms_hz", "sigma_hz", "peak_hz", "p99_hz", "sample_rate_hz")
    for r in results[1:]:
        for k in keys:
            assert r[k] == pytest.approx(results[0][k], rel=1e-12), k
        assert r["gaussianity"]["excess_kurtosis"] == pytest.approx(results[0]["gaussianity"]["excess_kurtosis"],
                                                                    rel=1e-9)
        assert [p["freq_hz"] for p in r["peaks"]] == pytest.approx([p["freq_hz"] for p in results[0]["peaks"]])


@pytest.mark.parametrize("case,needle", [
    ("npz-no-dataset", "name one with dataset"),
    ("h5-missing", "no dataset 'nope'"),
    ("npy-no-rate", "no sample rate"),
    ("npy-empty", "the record is empty"),
    ("npy-2d", "expected a 1-D array"),
    ("h5-rate-disagrees", "disagrees with the file's own"),
    ("garbage-h5", "not a readable .h5 record"),
])
def test_bad_record_files_one_line_exit_2(tmp_path, capsys, case, needle):
    volts = np.zeros(200)
    tsv, npy, npz, h5 = _formats(tmp_path, volts, 1000.0)
    argv = {"npz-no-dataset": [npz, "--sample-rate", "1000"], "h5-missing": [h5, "--dataset", "nope"],
            "npy-no-rate": [npy], "npy-2d": None, "npy-empty": None,
            "h5-rate-disagrees": [h5, "--dataset", "llrf/phase", "--sample-rate", "2000"],
            "garbage-h5": None}[case]
    if case == "npy-empty":
        np.save(tmp_path / "e.npy", np.zeros(0))
        argv = [tmp_path / "e.npy", "--sample-rate", "1000"]
    if case == "npy-2d":
        np.save(tmp_path / "m.npy", np.zeros((10, 10)))
        argv = [tmp_path / "m.npy", "--sample-rate", "1000"]
    if case == "garbage-h5":
        (tmp_path / "g.h5").write_bytes(b"not hdf5 at all" * 10)
        argv = [tmp_path / "g.h5", "--sample-rate", "1000"]
    code = main(["microphonics", *map(str, argv), *MIC, "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and needle in err, err


def test_campaign_records_from_hdf5_with_its_own_sample_rate(campaign, tmp_path):
    """A campaign whose online record is an HDF5 file carrying sample_rate_hz (no rate in the config)."""
    cfg, edit = campaign
    rec = np.loadtxt(tmp_path / "example_106mhz" / "online_cav1.tsv", comments="#")
    with h5py.File(tmp_path / "example_106mhz" / "cav1.h5", "w") as f:
        f.create_dataset("phase", data=rec).attrs["sample_rate_hz"] = 1000.0
    edit("""    - name: cav1
      file: example_106mhz/online_cav1.tsv
      columns: {phase_v: 0}
      sample_rate_hz: 1000""", """    - name: cav1
      file: example_106mhz/cav1.h5
      dataset: phase""")
    assert main(["validate", str(cfg)]) == 0
    from benchfit import load_campaign

    result = load_campaign(cfg).run()
    names = [r["name"] for r in result.microphonics["records"]]
    assert names == ["cav1", "cav2", "cav3", "cav4"]
    assert result.microphonics["records"][0]["sample_rate_hz"] == 1000.0


def test_decimation_keeps_the_detuning_and_halves_the_rate(tmp_path, capsys):
    rng = np.random.default_rng(9)
    volts = phase_error_rad(detuning_record(1.0, 81.5, 2000.0, 20.0, rng), 5e6, 106e6)
    np.save(tmp_path / "r.npy", volts)
    _, (full,) = _json(["microphonics", tmp_path / "r.npy", "--sample-rate", "2000", *MIC, "--json", "--quiet"],
                       capsys)
    _, (half,) = _json(["microphonics", tmp_path / "r.npy", "--sample-rate", "2000", "--decimate", "2", *MIC,
                        "--json", "--quiet"], capsys)
    assert half["sample_rate_hz"] == 1000.0 and half["decimation"] == 2 and half["n_samples"] == full["n_samples"] // 2
    # decimation keeps what lies below the new Nyquist frequency: the mode, and half of the white part
    from benchfit.calibration.detuning import detuning_from_phase_hz

    det = detuning_from_phase_hz(volts, 5e6, 106e6)
    spec = np.fft.rfft(det - det.mean())
    spec[np.fft.rfftfreq(det.size, 1 / 2000.0) > 500.0] = 0
    band_limited_rms = float(np.std(np.fft.irfft(spec, det.size)))
    assert half["rms_hz"] == pytest.approx(band_limited_rms, rel=0.01)
    assert half["rms_hz"] < full["rms_hz"]
    assert half["peaks"][0]["freq_hz"] == pytest.approx(full["peaks"][0]["freq_hz"], abs=0.2)


def test_progress_bar_on_long_surveys_at_a_terminal_only(monkeypatch):
    import sys

    from benchfit.progress import progress

    items = list(range(20))
    assert progress(items, "records") == items  # not a terminal (pytest captures stderr): no bar
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    bar = progress(items, "records")
    assert list(bar) == items and type(bar).__name__ == "tqdm"
    assert progress(items, "records", quiet=True) == items
    assert progress(items[:3], "records") == items[:3]  # short loops: no bar
