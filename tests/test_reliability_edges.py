"""Hostile input at the edges: one line and exit 2, never a traceback (catalogue items 5-8), and a fuzz
test of every reader and the config loader."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchfit.cli import main
from benchfit.config import load_config
from benchfit.errors import BenchfitError, ConfigError, InputError
from benchfit.fits.damper import WeightCurve, fit_damper
from benchfit.ingest import TableSpec, read_table
from benchfit.ingest.readers import KINDS
from benchfit.synth.config_template import example_config_text
from tests import campaigns

MODEL = ["--eps", "0.073", "--p", "0.34", "--xi1", "0.0013", "--xi2", "0.006"]
MIC = ["--k-v-per-rad", "1", "--loaded-q", "5e6", "--f-r", "106e6"]


def _code(argv, capsys):
    """Exit code and stderr of ``benchfit ARGV`` run in-process (an escaping exception fails the test)."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code
    return code, capsys.readouterr().err


def _assert_one_line_2(argv, capsys, needle=None):
    code, err = _code(argv, capsys)
    assert code == 2, (argv, err)
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("usage:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    if needle:
        assert needle in lines[0], lines[0]


# -- item 5: YAML bombs -----------------------------------------------------------------------------------

def _alias_bomb(levels=9):
    parts = ["&a0 [lol,lol,lol,lol,lol,lol,lol,lol,lol]"]
    parts += [f"&a{i} [" + ",".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, levels)]
    return "schema_version: 1\ncampaign:\n  name: x\n  cavity_id: [" + ", ".join(parts) + "]\n"


@pytest.mark.parametrize("text,needle", [
    (_alias_bomb(), "expands to more than"),
    ("schema_version: 1\ncampaign: {name: x, cavity_id: " + "[" * 5000 + "]" * 5000 + "}\n", "nested more than"),
])
def test_yaml_bombs_are_rejected_fast(tmp_path, capsys, text, needle):
    cfg = tmp_path / "bomb.yaml"
    cfg.write_text(text)
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=needle):
        load_config(cfg)
    assert time.perf_counter() - t0 < 2.0
    _assert_one_line_2(["validate", cfg], capsys, needle)


def test_error_messages_quote_values_truncated(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("schema_version: 1\ncampaign:\n  name: [" + ", ".join(f"item{i}" for i in range(5000)) + "]\n")
    with pytest.raises(ConfigError) as info:
        load_config(cfg)
    assert "expected a string" in str(info.value) and len(str(info.value)) < 300


# -- item 6: plain arguments ----------------------------------------------------------------------------

@pytest.mark.parametrize("argv", [
    ["microphonics", "REC", "--sample-rate", "0", *MIC],
    ["microphonics", "REC", "--sample-rate", "1e308", *MIC],
    ["microphonics", "REC", "--sample-rate", "1000", "--installed-weight", "1e-9", "--run", "R", *MIC],
    ["microphonics", "REC", "--sample-rate", "1000", "--installed-weight", "0", "--run", "R", *MIC],
    ["microphonics", "REC", "--sample-rate", "1000", "--k-v-per-rad", "0", "--loaded-q", "5e6", "--f-r", "106e6"],
    ["predict", "R", "--weights", "0.045"],
    ["predict", "R", "--weights", "1e308"],
    ["model", *MODEL, "--q", "1e308", "--json"],
    ["simulate", *MODEL, "--dim", "2", "--q", "1e308"],
    ["simulate", *MODEL, "--q", "0.1", "--periods", "1000000000", "--transient-csv", "t.csv"],
    ["model", "--eps", "1e308", "--p", "1e309", "--xi1", "0.001", "--xi2", "0.006"],
    ["run", "x.yaml", "--workers", "0"],
])
def test_plain_arguments_give_one_line(argv, capsys):
    _assert_one_line_2(argv, capsys)


def test_symlink_loop_and_files_in_the_way(campaign, tmp_path, capsys):
    cfg, edit = campaign
    loop = tmp_path / "example_106mhz" / "loop.tsv"
    os.symlink(loop, loop)
    edit("example_106mhz/damper_on_60g.tsv", "example_106mhz/loop.tsv")
    _assert_one_line_2(["validate", cfg], capsys, "loop.tsv")
    edit("example_106mhz/loop.tsv", "example_106mhz/damper_on_60g.tsv")
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    _assert_one_line_2(["synth", "--out", a_file], capsys, "not a directory")
    _assert_one_line_2(["stage", "analysis", cfg, "--dir", a_file], capsys, "not a directory")
    _assert_one_line_2(["run", cfg, "--out", a_file, "--quiet"], capsys, "not a directory")
    assert a_file.read_text() == "x"


def test_damaged_and_finished_runs(campaign, tmp_path, capsys):
    """A truncated run file, a stage into a finished run, and a report that escapes the user's text."""
    cfg, edit = campaign
    edit('name: "Example 106 MHz QWR bench campaign (synthetic)"', 'name: "Camp [x](http://evil) <b>bold</b> |"')
    edit("notes: \"Made by benchfit synth", "notes: \"*see* ![img](http://t) <script>x</script>")
    assert main(["run", str(cfg), "--quiet"]) == 0
    run = tmp_path / "runs" / "camp" / "run-001"
    md = (run / "report.md").read_text()
    assert "\\[x\\](http://evil)" in md and "\\<b\\>" in md and "\\!\\[img\\]" in md and "\\<script\\>" in md
    assert "[x](http" not in md and "<script>" not in md
    _assert_one_line_2(["stage", "analysis", cfg, "--dir", run], capsys, "finished run")
    full = (run / "damper_fit.json").read_text()
    (run / "damper_fit.json").write_text(full[: len(full) // 2])
    _assert_one_line_2(["predict", run, "--weights", "45"], capsys, "damper_fit.json")
    rec = tmp_path / "example_106mhz" / "online_cav1.tsv"
    _assert_one_line_2(["microphonics", rec, "--sample-rate", "1000", "--run", run, *MIC], capsys, "damper_fit.json")
    # the next run does not reuse the damaged one, and leaves it as it was
    assert main(["run", str(cfg), "--quiet", "--force"]) == 0
    assert (run / "damper_fit.json").read_text() == full[: len(full) // 2]
    assert json.loads((tmp_path / "runs" / "camp" / "run-002" / "damper_fit.json").read_text())["free"]


# -- item 7: the checker catches what would fail later -------------------------------------------------------

@pytest.mark.parametrize("old,new,key", [
    ("truth: example_106mhz/truth.json", "truth: example_106mhz/calibration.tsv", "truth"),
    ("truth: example_106mhz/truth.json", "truth: empty.json", "truth"),
    ("candidates_g: [45, 60, 85, 120]", "candidates_g: [0.045, 60]", "projection.candidates_g"),
    ("candidates_g: [45, 60, 85, 120]", "candidates_g: [0, 60]", "projection.candidates_g"),
    ("installed_weight_g: 120", "installed_weight_g: 0.5", "microphonics.installed_weight_g"),
    ("f_r_hz: 106.0e6", "f_r_hz: 1.0e308", "cavity.f_r_hz"),
    ("bench_loaded_q: 3000", "bench_loaded_q: 1.0e-300", "cavity.bench_loaded_q"),
    ("- weight_g: 60", "- weight_g: 1.0e308", "weight_g"),
    ("runs_dir: runs", "runs_dir: a_file", "output.runs_dir"),
    ("margins: [0.1, 0.3]", "margins: [0.1, 1.0e300]", "projection.margins"),
])
def test_validate_rejects_what_would_fail_later(campaign, tmp_path, capsys, old, new, key):
    cfg, edit = campaign
    (tmp_path / "empty.json").write_text("{}")
    (tmp_path / "a_file").write_text("x")
    edit(old, new)
    _assert_one_line_2(["validate", cfg], capsys, key)


# -- item 8: the smaller ones --------------------------------------------------------------------------------

def _table(tmp_path, text, kind="drive_sweep", columns=None, units=None):
    p = tmp_path / "t.tsv"
    p.write_text(text)
    return TableSpec(path=p, kind=kind, columns=columns or {"drive_v": "a", "reading_v": "b"}, units=units or {})


@pytest.mark.parametrize("cell", ["7_5.87", "\u0663", "0x10", "1,5", "1e5e3"])
def test_numbers_are_written_plainly(tmp_path, cell):
    spec = _table(tmp_path, f"a\tb\n1\t2\n2\t3\n3\t{cell}\n")
    with pytest.raises(InputError, match=r"t\.tsv:4: column 'b'"):
        read_table(spec)


def test_duplicated_header_name_is_refused(tmp_path):
    spec = _table(tmp_path, "a\tb\tb\n1\t2\t5\n2\t3\t6\n3\t4\t7\n")
    with pytest.raises(InputError, match=r"'b' appears 2 times .*indices 1, 2"):
        read_table(spec)


def test_unit_conversion_overflow_is_refused(tmp_path):
    spec = _table(tmp_path, "a\tb\n1\t2\n2\t3\n3\t7000\n", units={"reading_v": "dBV"})
    with pytest.raises(InputError, match=r"t\.tsv:4: .*overflows"):
        read_table(spec)


def test_fast_and_line_by_line_readers_agree(tmp_path):
    rng = np.random.default_rng(2)
    x = np.sort(rng.uniform(0.1, 2.0, 50))
    y = rng.uniform(1e-4, 1e-2, 50)
    body = "".join(f"{a:.9g}\t{b:.9g}\n" for a, b in zip(x, y, strict=True))
    plain = read_table(_table(tmp_path, "# export\na\tb\n" + body))
    # a comment line inside the data makes the block not plain: the line-by-line reader takes it
    lines = body.splitlines(keepends=True)
    mixed = read_table(_table(tmp_path, "# export\na\tb\n" + "".join(lines[:10]) + "# note\n" + "".join(lines[10:])))
    assert np.array_equal(plain.data.to_numpy(), mixed.data.to_numpy())
    assert plain.lines.tolist() == list(range(3, 53))
    assert mixed.lines.tolist() == list(range(3, 13)) + list(range(14, 54))


def test_runs_test_does_not_depend_on_row_order():
    data = campaigns.campaign(seed=5)
    rng = np.random.default_rng(0)
    shuffled = []
    for w in data.weights:
        k = rng.permutation(w.drive_v.size)
        shuffled.append(WeightCurve(w.weight_g, w.drive_v[k], w.detuning_hz[k], w.detuning_err_hz[k]))
    z1 = fit_damper(data, fit_proportional=False).free.extra["runs_z"]
    z2 = fit_damper(campaigns.DamperData(**{**data.__dict__, "weights": shuffled}),
                    fit_proportional=False).free.extra["runs_z"]
    assert z1 == pytest.approx(z2, abs=1e-9)


def test_synthesised_config_keeps_its_runs_beside_it():
    text = example_config_text("data", (120.0, 60.0), 1)
    assert "runs_dir: runs " in text


def test_large_record_memory_stays_near_the_file_size(tmp_path):
    path = tmp_path / "rec.tsv"
    rng = np.random.default_rng(0)
    with path.open("w") as fh:
        fh.write("phase_V\n")
        for _ in range(10):
            fh.write("\n".join(f"{v:.7e}" for v in 0.01 * rng.standard_normal(300_000)) + "\n")
    size_mb = path.stat().st_size / 2**20
    code = ("import resource, sys\n"
            "from pathlib import Path\n"
            "from benchfit.ingest import TableSpec, read_table\n"
            "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "t = read_table(TableSpec(path=Path(sys.argv[1]), kind='phase_record', columns={'phase_v': 'phase_V'}))\n"
            "print(len(t), (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) / 1024)\n")
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    n, grown_mb = out.stdout.split()
    assert int(n) == 3_000_000
    assert float(grown_mb) < 3.0 * size_mb, (grown_mb, size_mb)


# -- fuzz: arbitrary text and bytes raise only the project's errors -------------------------------------------

_FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@_FUZZ
@given(st.one_of(st.binary(max_size=400), st.text(max_size=400)), st.sampled_from(sorted(KINDS)),
       st.sampled_from(["auto", "comma", "tab", "whitespace"]))
def test_readers_raise_only_project_errors(tmp_path, payload, kind, delimiter):
    p = tmp_path / "fuzz.txt"
    if isinstance(payload, bytes):
        p.write_bytes(payload)
    else:
        p.write_text(payload, encoding="utf-8", errors="surrogatepass")
    roles = KINDS[kind][0]
    columns = {r: i for i, (r, spec) in enumerate(roles.items()) if spec.required}
    try:
        read_table(TableSpec(path=p, kind=kind, columns=columns, delimiter=delimiter))
    except BenchfitError:
        pass


_YAMLISH = st.text(alphabet=st.sampled_from(list("abc:- \n[]{}&*!|>'\"#0123456789.e,")), max_size=300)


@_FUZZ
@given(st.one_of(_YAMLISH, st.text(max_size=300), st.binary(max_size=300)))
def test_config_loader_raises_only_project_errors(tmp_path, payload):
    p = tmp_path / "fuzz.yaml"
    if isinstance(payload, bytes):
        p.write_bytes(payload)
    else:
        p.write_text(payload, encoding="utf-8", errors="surrogatepass")
    try:
        load_config(p)
    except BenchfitError:
        pass
