"""Acquired records as the files benchfit reads: one HDF5 file per PV and piece (the layout of ``benchfit
microphonics`` and a campaign's ``microphonics.records``: one dataset, its ``sample_rate_hz`` attribute), each
written whole or not at all, and a ``survey.yaml`` fragment that lists them."""

import json
import os
import re
import socket
from pathlib import Path

import numpy as np

DATASET = "phase_v"


def file_stem(pv):
    """A file stem for a PV name (``P:cav1:PHASE_ERR`` -> ``P_cav1_PHASE_ERR``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", pv).strip("_") or "pv"


def write_record(path: Path, samples, *, sample_rate_hz, pv, egu, t_first, gaps, incomplete, reason=None,
                 k_v_per_rad=None, server=None, piece=(1, 1)):
    """One record as HDF5 (dataset ``phase_v``, volts) with what the control system said of it as attributes;
    through a hidden temporary file, so that an interrupted write leaves nothing."""
    import h5py

    path = Path(path)
    tmp = path.with_name(f".{path.name}.part-{os.getpid()}")
    x = np.asarray(samples, dtype=float)
    try:
        with h5py.File(tmp, "w") as f:
            ds = f.create_dataset(DATASET, data=x)
            ds.attrs["sample_rate_hz"] = float(sample_rate_hz)
            ds.attrs["pv"] = pv
            ds.attrs["egu"] = egu or ""
            ds.attrs["first_timestamp"] = float(t_first)
            ds.attrs["last_timestamp"] = float(t_first + (x.size - 1) / sample_rate_hz) if x.size else float(t_first)
            ds.attrs["gaps"] = json.dumps(gaps)
            ds.attrs["incomplete"] = bool(incomplete)
            ds.attrs["incomplete_because"] = reason or ""
            ds.attrs["host"] = socket.gethostname()
            ds.attrs["server"] = server or ""
            ds.attrs["piece"] = f"{piece[0]} of {piece[1]}"
            if k_v_per_rad is not None:
                ds.attrs["k_v_per_rad"] = float(k_v_per_rad)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_fragment(out_dir: Path, records, k_v_per_rad=None, note=""):
    """``survey.yaml``: the records as a campaign's ``microphonics`` section takes them (paths relative to it)."""
    lines = ["# benchfit acquire: online records from EPICS Channel Access" + (f"; {note}" if note else ""),
             "# a campaign's microphonics section takes these (file paths relative to this folder);",
             "# `benchfit microphonics *.h5 --grid` reads the same files",
             "microphonics:"]
    if k_v_per_rad is not None:
        lines.append(f"  k_v_per_rad: {k_v_per_rad!r}")
    lines.append("  records:")
    for name, file in records:
        lines += [f"    - name: {json.dumps(name)}", f"      file: {json.dumps(file)}"]
    path = Path(out_dir) / "survey.yaml"
    tmp = path.with_name(f".survey.yaml.part-{os.getpid()}")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path
