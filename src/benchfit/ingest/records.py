"""What an online phase record needs before anything is computed from it: its sample rate (from its time column,
the file, or the config) and enough samples after its decimation."""

import numpy as np

from benchfit.errors import InputError


def sample_rate(table, rec_settings):
    """Samples per second of a record: from its time column (checked uniform) or the configured rate."""
    if table.has("time_s"):
        t = table.column("time_s")
        dt = np.diff(t)
        med = float(np.median(dt))
        if np.max(np.abs(dt - med)) > 1e-3 * med:
            k = int(np.argmax(np.abs(dt - med))) + 1
            raise InputError(f"{table.path}:{table.lines[k]}: time column is not uniformly sampled "
                             f"(step {dt[k - 1]:g} s, expected {med:g} s)")
        fs = 1.0 / med
        given = rec_settings.get("sample_rate_hz")
        if given and abs(given - fs) > 1e-3 * fs:
            raise InputError(f"{table.path}: sample_rate_hz {given:g} disagrees with the time column ({fs:g} Hz)")
        return fs
    given, own = rec_settings.get("sample_rate_hz"), table.attrs.get("sample_rate_hz")
    if own is not None:
        if not (0 < own <= 1e9):
            raise InputError(f"{table.path}: the file's sample_rate_hz {own:g} is not a sample rate")
        if given and abs(given - own) > 1e-6 * own:
            raise InputError(f"{table.path}: sample_rate_hz {given:g} disagrees with the file's own ({own:g} Hz)")
        return float(own)
    if not given:
        raise InputError(f"{table.path}: no sample rate: give sample_rate_hz (--sample-rate) or a time column")
    return float(given)


#: samples a record needs for a spectrum (here and in microphonics.analysis: decimate, analyse_record)
MIN_RECORD_SAMPLES = 64


def check_record(rec, table, decimate):
    """What a record needs before anything is computed: a sample rate, and after its decimation by ``decimate`` at
    least MIN_RECORD_SAMPLES samples."""
    sample_rate(table, rec)
    k = decimate
    if len(table) // k < MIN_RECORD_SAMPLES:
        raise InputError(f"{table.path}: decimate {k} leaves {len(table) // k} of its {len(table)} samples, at "
                         f"least {MIN_RECORD_SAMPLES} needed for a spectrum (record {rec['name']})")
