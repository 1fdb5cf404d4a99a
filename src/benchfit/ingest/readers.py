"""Readers for a campaign's instrument tables: CSV, TSV or whitespace-separated text.

A file may start with comment lines and a header block (instrument exports carry one);
columns are chosen by name or by 0-based index, each with a declared unit converted once,
here. Every file is checked, and each problem is one :class:`InputError` that names the
file, the line or column and what was expected. Raw files are only read, never written.

Nothing is dropped silently: points removed by a rule the user declared (say, above the
detector's linear range) are returned in :attr:`Table.excluded` with their line numbers.
"""

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from benchfit.errors import InputError
from benchfit.ingest.units import check_unit, to_canonical


@dataclass(frozen=True)
class Role:
    """One column a table kind needs: its quantity (for units) and its checks."""

    quantity: str
    required: bool = True
    positive: bool = False
    increasing: bool = False
    unique: bool = False
    default_unit: str = ""


#: table kind -> (roles, minimum number of points)
KINDS = {
    "calibration": ({
        "offset_hz": Role("frequency", unique=True, default_unit="Hz"),
        "detector_v": Role("voltage", default_unit="V"),
    }, 4),
    "resonance": ({
        "freq_hz": Role("frequency", positive=True, increasing=True, default_unit="Hz"),
        "reading_v": Role("amplitude", positive=True, default_unit="V"),
        "reading_err_v": Role("amplitude", required=False, positive=True, default_unit="V"),
    }, 7),
    "ringdown": ({
        "time_s": Role("time", increasing=True, default_unit="s"),
        "reading_v": Role("amplitude", positive=True, default_unit="V"),
    }, 5),
    "drive_sweep": ({
        "drive_v": Role("amplitude", positive=True, unique=True, default_unit="V"),
        "reading_v": Role("amplitude", positive=True, default_unit="V"),
        "freq_hz": Role("frequency", required=False, positive=True, default_unit="Hz"),
        "reading_err_v": Role("amplitude", required=False, positive=True, default_unit="V"),
    }, 3),
    "frequency_sweep": ({  # damper on, one drive: rows in either frequency order (the sweep's direction)
        "freq_hz": Role("frequency", positive=True, unique=True, default_unit="Hz"),
        "reading_v": Role("amplitude", positive=True, default_unit="V"),
        "reading_err_v": Role("amplitude", required=False, positive=True, default_unit="V"),
    }, 7),
    "phase_record": ({
        "time_s": Role("time", required=False, increasing=True, default_unit="s"),
        "phase_v": Role("voltage", default_unit="V"),
    }, 16),
}

DELIMITERS = {"auto": None, "comma": ",", "tab": "\t", "semicolon": ";", "whitespace": " "}


@dataclass(frozen=True)
class ExcludeRule:
    """Exclude points whose ``role`` value is above (or below) ``limit`` (canonical units)."""

    role: str
    above: float | None = None
    below: float | None = None
    reason: str = ""


@dataclass(frozen=True)
class TableSpec:
    """Where a table is and how to read it."""

    path: Path
    kind: str
    columns: dict  # role -> column name (str) or 0-based index (int)
    units: dict = field(default_factory=dict)  # role -> unit
    delimiter: str = "auto"
    comment: str = "#"
    skip_rows: int = 0
    exclude: tuple = ()
    dataset: str | None = None  # the array in an .npz or HDF5 record


@dataclass
class Table:
    """A checked table in canonical units; ``lines`` are the source line numbers (1-based)."""

    kind: str
    path: Path
    data: pd.DataFrame
    lines: np.ndarray
    excluded: list = field(default_factory=list)
    attrs: dict = field(default_factory=dict)  # what the file says of itself (an HDF5 record's sample_rate_hz)

    def __len__(self):
        return len(self.data)

    def column(self, role):
        return self.data[role].to_numpy()

    def has(self, role):
        return role in self.data.columns


def _split(line, delim):
    if delim == " ":
        return line.split()
    return [f.strip().strip('"').strip("'") for f in line.split(delim)]


#: a number as instruments write it: ASCII digits, optional sign, point and exponent (no "7_5", no "٣")
_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?", re.ASCII)
_NONFINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.ASCII | re.IGNORECASE)


def _parse_number(text):
    """float(text) for a plainly written number; ValueError for anything else (NaN and inf parse, and
    are rejected by the caller with their own message)."""
    if _NUMBER.fullmatch(text) or _NONFINITE.fullmatch(text):
        return float(text)
    raise ValueError(text)


def _is_number(text):
    return bool(_NUMBER.fullmatch(text) or _NONFINITE.fullmatch(text))


def _detect_delimiter(line):
    for d in ("\t", ",", ";"):
        if d in line:
            return d
    return " "


@dataclass
class _Head:
    """The part of a file before the data: the header line, the first data line and where it starts."""

    header: list | None
    header_line: int | None
    first_line: int  # 1-based line number of the first data line
    offset: int  # byte offset of the first data line
    delim: str


def _open_checked(path: Path, where):
    try:
        if path.is_dir():
            raise InputError(f"{where}: is a directory, expected a data file")
        return open(path, "rb")  # noqa: SIM115 - closed by the caller
    except FileNotFoundError:
        raise InputError(f"{where}: file not found") from None
    except OSError as exc:
        raise InputError(f"{where}: cannot read ({exc.strerror})") from None


def _decode(raw: bytes, n, where):
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{where}: not a text file (cannot decode line {n} as UTF-8)") from None
    return text.lstrip("\ufeff") if n == 1 else text


def _scan_head(fh, spec, delim, where) -> _Head:
    """Read lines until the first one whose fields are all numbers (after comments and skip_rows)."""
    comment = tuple(spec.comment) if spec.comment else ()
    skipped = 0
    previous = None  # (line number, text) of the last non-comment line before the data
    n = 0
    while True:
        pos = fh.tell()
        raw = fh.readline()
        if not raw:
            if previous is None and skipped == 0:
                raise InputError(f"{where}: no data lines")
            raise InputError(f"{where}: no numeric data lines found")
        n += 1
        s = _decode(raw, n, where).strip()
        if not s or (comment and s.startswith(comment)):
            continue
        if skipped < spec.skip_rows:
            skipped += 1
            continue
        d = delim or _detect_delimiter(s)
        fields = _split(s, d)
        if fields and all(_is_number(f) for f in fields):
            header = _split(previous[1], d) if previous else None
            return _Head(header, previous[0] if previous else None, n, pos, d)
        previous = (n, s)


def _fast_block(fh, head: _Head, spec, index):
    """The numeric block parsed by pandas' C reader (memory ~ the values, not Python objects per cell).

    Returns (values per role, line numbers) or None when the block is not plain (comment characters,
    blank lines, short or long lines, odd cells, non-finite values): the line-by-line reader then
    parses it and names the offending line.
    """
    comment = spec.comment or ""
    fh.seek(head.offset)
    n_lines, n_comment, last = 0, 0, b"\n"
    while True:
        chunk = fh.read(1 << 20)
        if not chunk:
            break
        n_lines += chunk.count(b"\n")
        n_comment += sum(chunk.count(c.encode()) for c in comment if c.isascii())
        last = chunk[-1:]
    if last != b"\n":
        n_lines += 1
    if n_comment or any(not c.isascii() for c in comment):
        return None
    fh.seek(head.offset)
    cols = sorted({col for col, _ in index.values()})
    try:
        df = pd.read_csv(fh, sep=r"\s+" if head.delim == " " else head.delim, header=None, usecols=cols,
                         dtype=np.float64, engine="c", skipinitialspace=True, skip_blank_lines=False,
                         encoding="utf-8")
    except (ValueError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, IndexError):
        return None
    if len(df) != n_lines:
        return None
    values = {}
    for role, (col, _) in index.items():
        v = df[col].to_numpy(dtype=float)
        if not np.all(np.isfinite(v)):
            return None
        values[role] = v
    return values, np.arange(head.first_line, head.first_line + len(df))


def _slow_block(fh, head: _Head, spec, index, where):
    """The numeric block line by line: the reference reader, which names the first bad line."""
    comment = tuple(spec.comment) if spec.comment else ()
    fh.seek(head.offset)
    values = {role: [] for role in index}
    lines = []
    for n, raw in enumerate(fh, start=head.first_line):
        s = _decode(raw, n, where).strip()
        if not s or (comment and s.startswith(comment)):
            continue
        fields = _split(s, head.delim)
        for role, (col, label) in index.items():
            if col >= len(fields):
                raise InputError(f"{where}:{n}: expected a value in column {label}, the line has "
                                 f"{len(fields)} fields")
            cell = fields[col]
            try:
                v = _parse_number(cell)
            except ValueError:
                raise InputError(f"{where}:{n}: column {label}: {_short(cell)} is not a number") from None
            if not math.isfinite(v):
                raise InputError(f"{where}:{n}: column {label}: {cell} is not allowed (expected a finite number)")
            values[role].append(v)
        lines.append(n)
    return {k: np.asarray(v, dtype=float) for k, v in values.items()}, np.asarray(lines, dtype=int)


def _short(text, limit=40):
    return repr(text if len(text) <= limit else text[:limit] + "...")


def read_table(spec: TableSpec) -> Table:
    """Read and check one table; raise :class:`InputError` with file and line on any problem."""
    if spec.kind not in KINDS:
        raise InputError(f"{spec.path}: unknown table kind {spec.kind!r}; expected one of {', '.join(KINDS)}")
    roles, min_points = KINDS[spec.kind]
    where = str(spec.path)
    if spec.kind == "phase_record" and Path(spec.path).suffix.lower() in BINARY_RECORDS:
        for role, unit in spec.units.items():
            if role in roles:
                check_unit(roles[role].quantity, unit, f"{where}: column role {role!r}")
        return _binary_record(spec, roles, min_points, where)
    _check_roles(spec, roles, where)
    if spec.delimiter not in DELIMITERS:
        raise InputError(f"{where}: unknown delimiter {spec.delimiter!r}; expected one of {', '.join(DELIMITERS)}")
    with _open_checked(Path(spec.path), where) as fh:
        try:
            head = _scan_head(fh, spec, DELIMITERS[spec.delimiter], where)
            index = _resolve_columns(spec, roles, head.header, head.header_line, where)
            block = _fast_block(fh, head, spec, index)
            values, lines = block if block is not None else _slow_block(fh, head, spec, index, where)
        except OSError as exc:
            raise InputError(f"{where}: cannot read ({exc.strerror})") from None

    data = {}
    for role, vals in values.items():
        unit = spec.units.get(role, roles[role].default_unit)
        label = f"{where}: column {index[role][1]}"
        with np.errstate(over="ignore"):
            conv = to_canonical(vals, roles[role].quantity, unit, where=label)
        bad = np.flatnonzero(~np.isfinite(conv))
        if bad.size:
            k = bad[0]
            raise InputError(f"{where}:{lines[k]}: column {index[role][1]}: {vals[k]:g} {unit} overflows on "
                             f"conversion (expected a finite value)")
        data[role] = conv
    df = pd.DataFrame(data)
    _check_values(df, lines, roles, index, where)
    attrs = {}
    if spec.kind == "phase_record":
        df, lines, excluded, attrs = _record_exclusions(df, lines, spec.exclude, min_points, where)
    else:
        df, lines, excluded = _apply_exclusions(df, lines, spec.exclude, where)
    if len(df) < min_points:
        raise InputError(f"{where}: {len(df)} usable points, at least {min_points} needed for a "
                         f"{spec.kind} table")
    return Table(kind=spec.kind, path=Path(spec.path), data=df.reset_index(drop=True), lines=lines,
                 excluded=excluded, attrs=attrs)


#: record files that are arrays, not text: NumPy .npy (one 1-D array) and .npz, HDF5
BINARY_RECORDS = (".npy", ".npz", ".h5", ".hdf5")


def _binary_record(spec: TableSpec, roles, min_points, where):
    """A phase record from a NumPy or HDF5 file: one 1-D array of detector volts (``dataset`` picks it)."""
    path = Path(spec.path)
    if not path.is_file():
        raise InputError(f"{where}: file not found")
    suffix = path.suffix.lower()
    attrs = {}
    try:
        if suffix == ".npy":
            arr = np.load(path, mmap_mode="r", allow_pickle=False)
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                arr = z[_pick(list(z.files), spec.dataset, where, "array")]
        else:
            arr, attrs = _hdf5_dataset(path, spec.dataset, where)
    except InputError:
        raise
    except (ValueError, OSError, EOFError, KeyError) as exc:
        raise InputError(f"{where}: not a readable {suffix} record ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())[:120]})") from None
    arr = np.asarray(arr)
    if arr.ndim != 1:
        raise InputError(f"{where}: expected a 1-D array of detector samples, got shape {arr.shape}")
    if arr.size == 0:
        raise InputError(f"{where}: the record is empty")
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise InputError(f"{where}: expected real numbers, got dtype {arr.dtype}")
    unit = spec.units.get("phase_v", roles["phase_v"].default_unit)
    values = to_canonical(np.asarray(arr, dtype=float), roles["phase_v"].quantity, unit, where=where)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise InputError(f"{where}: sample {bad[0]} is {values[bad[0]]} (expected a finite number)")
    if values.size < min_points:
        raise InputError(f"{where}: {values.size} samples, at least {min_points} needed for a phase record")
    if "time_s" in spec.columns:
        raise InputError(f"{where}: an array record has no time column; give its sample_rate_hz")
    df, lines, excluded, kept = _record_exclusions(pd.DataFrame({"phase_v": values}), np.arange(values.size),
                                                   spec.exclude, min_points, where)
    return Table(kind=spec.kind, path=path, data=df.reset_index(drop=True), lines=lines, excluded=excluded,
                 attrs={**attrs, **kept})


def _pick(names, wanted, where, what):
    if wanted is not None:
        if wanted not in names:
            raise InputError(f"{where}: no {what} {wanted!r}; the file has {', '.join(map(repr, names)) or 'none'}")
        return wanted
    if len(names) != 1:
        raise InputError(f"{where}: {len(names)} {what}s ({', '.join(map(repr, names[:10]))}): name one with "
                         f"dataset (--dataset)")
    return names[0]


def _hdf5_dataset(path, wanted, where):
    import h5py

    with h5py.File(path, "r") as f:
        names = []
        f.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
        key = _pick(names, wanted.strip("/") if wanted else None, where, "dataset")
        ds = f[key]
        arr = ds[()]
        attrs = {}
        if "sample_rate_hz" in ds.attrs:
            raw = np.asarray(ds.attrs["sample_rate_hz"])
            try:
                if raw.dtype == bool or not np.issubdtype(raw.dtype, np.number) or raw.size != 1:
                    raise TypeError
                attrs["sample_rate_hz"] = float(raw.reshape(-1)[0])
            except (TypeError, ValueError, IndexError):
                raise InputError(f"{where}: dataset {key!r}: attribute sample_rate_hz is "
                                 f"{str(raw.tolist())[:40]}, not a number of hertz") from None
    return arr, attrs


def _check_roles(spec, roles, where):
    for role in spec.columns:
        if role not in roles:
            raise InputError(f"{where}: unknown column role {role!r} for a {spec.kind} table; "
                             f"expected one of {', '.join(roles)}")
    for role, r in roles.items():
        if r.required and role not in spec.columns:
            raise InputError(f"{where}: no column given for {role!r} (a {spec.kind} table needs "
                             f"{', '.join(k for k, v in roles.items() if v.required)})")
    for role, unit in spec.units.items():
        if role not in roles:
            raise InputError(f"{where}: unit given for unknown column role {role!r}")
        check_unit(roles[role].quantity, unit, f"{where}: column role {role!r}")


def _resolve_columns(spec, roles, header, header_line, where):
    index = {}
    for role, col in spec.columns.items():
        if isinstance(col, bool) or not isinstance(col, (int, str)):
            raise InputError(f"{where}: column for {role!r} must be a name or a 0-based index, got {col!r}")
        if isinstance(col, int):
            if col < 0:
                raise InputError(f"{where}: column index for {role!r} must be >= 0, got {col}")
            index[role] = (col, f"#{col}")
            continue
        if header is None:
            raise InputError(f"{where}: column {col!r} chosen by name but the file has no header line")
        if col not in header:
            raise InputError(f"{where}:{header_line}: missing column {col!r}; the header has "
                             f"{', '.join(repr(h) for h in header[:20])}" + (", ..." if len(header) > 20 else ""))
        if header.count(col) > 1:
            at = [i for i, h in enumerate(header) if h == col]
            raise InputError(f"{where}:{header_line}: column {col!r} appears {len(at)} times in the header "
                             f"(indices {', '.join(map(str, at))}): choose it by its 0-based index")
        index[role] = (header.index(col), repr(col))
    return index


def _check_values(df, lines, roles, index, where):
    for role in df.columns:
        r = roles[role]
        label = index[role][1]
        v = df[role].to_numpy()
        if r.positive:
            bad = np.nonzero(v <= 0)[0]
            if bad.size:
                k = bad[0]
                raise InputError(f"{where}:{lines[k]}: column {label}: expected a value > 0, got {v[k]:g}")
        if r.increasing:
            bad = np.nonzero(np.diff(v) <= 0)[0]
            if bad.size:
                k = bad[0] + 1
                raise InputError(f"{where}:{lines[k]}: column {label} is not increasing ({v[k]:g} after "
                                 f"{v[k - 1]:g}); the sweep must be in order")
        if r.unique:
            seen = {}
            for k, x in enumerate(v):
                if x in seen:
                    raise InputError(f"{where}:{lines[k]}: column {label}: duplicated point {x:g} "
                                     f"(also at line {lines[seen[x]]})")
                seen[x] = k


def _record_exclusions(df, lines, rules, min_points, where):
    """A time series cannot be spliced: the samples the rules exclude are listed as for any table, and the record
    keeps its longest stretch without any (``attrs`` says which and how much else was left out)."""
    keep, excluded = _exclusion_mask(df, lines, rules, where)
    if keep.all():
        return df, lines, excluded, {}
    # the longest run of kept samples
    edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.astype(np.int8), [0]])))
    starts, stops = edges[::2], edges[1::2]
    if starts.size == 0:
        raise InputError(f"{where}: the exclusion rules leave no sample of the record")
    k = int(np.argmax(stops - starts))
    a, b = int(starts[k]), int(stops[k])
    if b - a < min_points:
        raise InputError(f"{where}: the longest stretch without excluded samples has {b - a} samples (lines "
                         f"{lines[a]}-{lines[b - 1]}), at least {min_points} needed: a record is analysed without "
                         "splicing its pieces")
    attrs = {"kept_stretch": {"first_line": int(lines[a]), "last_line": int(lines[b - 1]), "samples": b - a,
                              "left_out_between_exclusions": int(keep.sum()) - (b - a)}}
    return df.iloc[a:b], lines[a:b], excluded, attrs


def _apply_exclusions(df, lines, rules, where):
    keep, excluded = _exclusion_mask(df, lines, rules, where)
    return df[keep], lines[keep], excluded


def _exclusion_mask(df, lines, rules, where):
    keep = np.ones(len(df), dtype=bool)
    excluded = []
    for rule in rules:
        if rule.role not in df.columns:
            raise InputError(f"{where}: exclusion rule names column role {rule.role!r}, which this table "
                             f"does not have")
        v = df[rule.role].to_numpy()
        mask = np.zeros(len(v), dtype=bool)
        if rule.above is not None:
            mask |= v > rule.above
        if rule.below is not None:
            mask |= v < rule.below
        for k in np.nonzero(mask & keep)[0]:
            excluded.append({"line": int(lines[k]), "role": rule.role, "value": float(v[k]),
                             "rule": rule.reason or _describe(rule)})
        keep &= ~mask
    return keep, excluded


def _describe(rule):
    parts = []
    if rule.above is not None:
        parts.append(f"{rule.role} > {rule.above:g}")
    if rule.below is not None:
        parts.append(f"{rule.role} < {rule.below:g}")
    return " or ".join(parts)
