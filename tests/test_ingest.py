"""Instrument table readers: formats, units, and one clear error per kind of bad input."""

import math

import numpy as np
import pytest

from benchfit.errors import InputError
from benchfit.ingest import ExcludeRule, TableSpec, read_table

DSA_HEADER = """# DSA export
# Instrument: dynamic signal analyser
Date: 2026-11-03
Source level sweep
drive\treading\tfreq
"""


def _write(tmp_path, text, name="t.txt"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _drive_spec(path, **kw):
    cols = kw.pop("columns", {"drive_v": "drive", "reading_v": "reading"})
    return TableSpec(path=path, kind="drive_sweep", columns=cols, **kw)


def test_tsv_with_header_block_and_units(tmp_path):
    body = "".join(f"{d}\t{r}\t68.0\n" for d, r in [(10, 1.0), (20, 2.0), (40, 4.1)])
    p = _write(tmp_path, DSA_HEADER + body)
    t = read_table(_drive_spec(p, units={"drive_v": "mV", "reading_v": "Vrms"}))
    np.testing.assert_allclose(t.column("drive_v"), [0.01, 0.02, 0.04])
    np.testing.assert_allclose(t.column("reading_v"), np.array([1.0, 2.0, 4.1]) * math.sqrt(2))
    assert list(t.lines) == [6, 7, 8]
    assert t.excluded == []


def test_csv_by_index_and_dbv(tmp_path):
    p = _write(tmp_path, "# comment\n1.0, -20\n2.0, -14\n3.0, -10.5\n")
    spec = TableSpec(path=p, kind="drive_sweep", columns={"drive_v": 0, "reading_v": 1},
                     units={"reading_v": "dBVpk"})
    t = read_table(spec)
    assert t.column("reading_v")[0] == pytest.approx(0.1)


def test_whitespace_separated(tmp_path):
    p = _write(tmp_path, "f  a\n67.0  1.0\n67.5  2.0\n68.0  9.0\n68.5  2.0\n69.0 1.0\n69.5 0.5\n70 0.3\n")
    t = read_table(TableSpec(path=p, kind="resonance", columns={"freq_hz": "f", "reading_v": "a"}))
    assert len(t) == 7


def test_exclusions_are_listed_not_dropped_silently(tmp_path):
    p = _write(tmp_path, "drive,reading\n1,0.1\n2,0.2\n3,0.3\n4,9.5\n")
    spec = _drive_spec(p, exclude=(ExcludeRule("reading_v", above=5.0, reason="above the detector's linear range"),))
    t = read_table(spec)
    assert len(t) == 3
    assert t.excluded == [{"line": 5, "role": "reading_v", "value": 9.5,
                           "rule": "above the detector's linear range"}]


@pytest.mark.parametrize(
    ("text", "spec_kw", "needle"),
    [
        ("drive,readng\n1,0.1\n2,0.2\n3,0.3\n", {}, ":1: missing column 'reading'; the header has 'drive', 'readng'"),
        ("drive,reading\n1,0.1\n2,abc\n3,0.3\n", {}, ":3: column 'reading': 'abc' is not a number"),
        ("drive,reading\n1,0.1\n2,nan\n3,0.3\n", {}, ":3: column 'reading': nan is not allowed"),
        ("drive,reading\n1,0.1\n2,inf\n3,0.3\n", {}, ":3: column 'reading': inf is not allowed"),
        ("drive,reading\n1,0.1\n0,0.2\n3,0.3\n", {}, ":3: column 'drive': expected a value > 0, got 0"),
        ("drive,reading\n1,0.1\n-2,0.2\n3,0.3\n", {}, ":3: column 'drive': expected a value > 0, got -2"),
        ("drive,reading\n1,0.1\n2,0.2\n1,0.3\n", {}, ":4: column 'drive': duplicated point 1 (also at line 2)"),
        ("drive,reading\n1,0.1\n2,0.2\n", {}, "2 usable points, at least 3 needed"),
        ("drive,reading\n1,0.1\n2\n3,0.3\n", {}, ":3: expected a value in column 'reading'"),
        ("drive,reading\n1,0.1\n2,0.2\n3,0.3\n", {"units": {"drive_v": "furlong"}}, "unknown unit 'furlong'"),
        ("drive,reading\n1,0.1\n2,0.2\n3,0.3\n", {"units": {"reading_v": "Hz"}}, "unknown unit 'Hz'"),
        ("a,b\nx,y\n", {}, "no numeric data lines"),
        ("", {}, "no data lines"),
    ],
)
def test_bad_drive_tables(tmp_path, text, spec_kw, needle):
    p = _write(tmp_path, text, "bad.csv")
    with pytest.raises(InputError) as exc:
        read_table(_drive_spec(p, **spec_kw))
    msg = str(exc.value)
    assert needle in msg
    assert msg.startswith(str(p))
    assert "\n" not in msg


def test_unsorted_sweep(tmp_path):
    p = _write(tmp_path, "f,a\n67,1\n68,2\n67.5,3\n69,1\n70,1\n71,1\n72,1\n")
    with pytest.raises(InputError, match=r":4: column 'f' is not increasing \(67.5 after 68\)"):
        read_table(TableSpec(path=p, kind="resonance", columns={"freq_hz": "f", "reading_v": "a"}))


def test_missing_file_and_bad_roles(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        read_table(_drive_spec(tmp_path / "nope.csv"))
    p = _write(tmp_path, "drive,reading\n1,0.1\n2,0.2\n3,0.3\n")
    with pytest.raises(InputError, match="unknown column role 'drv'"):
        read_table(_drive_spec(p, columns={"drv": "drive", "reading_v": "reading"}))
    with pytest.raises(InputError, match="no column given for 'reading_v'"):
        read_table(_drive_spec(p, columns={"drive_v": "drive"}))
    with pytest.raises(InputError, match="unknown table kind"):
        read_table(TableSpec(path=p, kind="spectrum", columns={}))


def test_raw_file_is_not_modified(tmp_path):
    text = "drive,reading\n1,0.1\n2,0.2\n3,0.3\n"
    p = _write(tmp_path, text)
    read_table(_drive_spec(p))
    assert p.read_text() == text
