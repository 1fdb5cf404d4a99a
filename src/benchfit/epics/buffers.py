"""Successive waveform buffers of one PV joined into pieces of contiguous samples, split at every gap.

An LLRF controller publishes the tuner-loop phase error as a waveform PV: N samples at a fixed rate fs, posted as
the next buffer fills, each stamped with its first sample's EPICS time. Buffer k + 1 follows buffer k when its
timestamp is the previous one plus N_k / fs (within a quarter of a buffer). Otherwise:

- later than that by a buffer or more: buffers were missed (a monitor queue overflowed, the IOC skipped one): a
  gap, reported with its time and length, and a new piece starts;
- earlier (or the same samples again under a new timestamp): a repeated buffer, also a gap: the samples it
  stands for are not known;
- the same timestamp and the same samples: the same buffer notified twice (Channel Access sends the current
  value again, e.g. on reconnection); dropped, counted.

Nothing is ever joined across a gap.
"""

from dataclasses import dataclass, field

import numpy as np

#: a buffer may start this share of the previous buffer's length early or late and still follow it
TIMING_TOLERANCE = 0.25


@dataclass
class Piece:
    """Contiguous samples from ``t0`` (the first sample's EPICS time, s)."""

    t0: float
    chunks: list = field(default_factory=list)
    n: int = 0

    def end(self, fs):
        """The time just after the last sample."""
        return self.t0 + self.n / fs

    def samples(self):
        return np.concatenate(self.chunks) if self.chunks else np.zeros(0)


class BufferJoiner:
    """Buffers of one PV at ``sample_rate_hz`` in, pieces of contiguous samples and the gaps between them out."""

    def __init__(self, sample_rate_hz):
        if not sample_rate_hz > 0:
            raise ValueError(f"the sample rate must be > 0, got {sample_rate_hz}")
        self.fs = float(sample_rate_hz)
        self.pieces = []
        self.gaps = []
        self.duplicates = 0
        self._last = None  # (timestamp, samples) of the last buffer taken

    def add(self, timestamp, values):
        """Take one buffer; returns "joined", "first", "gap" or "duplicate"."""
        values = np.array(values, dtype=float, copy=True).reshape(-1)
        if self._last is None:
            self.pieces.append(Piece(float(timestamp), [values], values.size))
            self._last = (float(timestamp), values)
            return "first"
        t_prev, v_prev = self._last
        if timestamp == t_prev and np.array_equal(values, v_prev):
            self.duplicates += 1
            return "duplicate"
        piece = self.pieces[-1]
        expected = piece.end(self.fs)
        late = float(timestamp) - expected
        tol = TIMING_TOLERANCE * v_prev.size / self.fs
        repeated = np.array_equal(values, v_prev)
        if abs(late) <= tol and not repeated:
            piece.chunks.append(values)
            piece.n += values.size
            kind = "joined"
        else:
            if repeated:
                why = "the previous buffer's samples again under a new timestamp (a repeated buffer)"
            elif late > 0:
                why = f"{late:.4g} s of samples missing (about {late * self.fs / v_prev.size:.3g} buffers)"
            else:
                why = f"a buffer stamped {-late:.4g} s before the previous one ended (a repeated or reordered buffer)"
            self.gaps.append({"time": expected, "missing_s": max(late, 0.0), "after_samples": self.total(),
                              "reason": why})
            self.pieces.append(Piece(float(timestamp), [values], values.size))
            kind = "gap"
        self._last = (float(timestamp), values)
        return kind

    def total(self):
        """Samples taken so far, all pieces."""
        return sum(p.n for p in self.pieces)

    def span(self):
        """Seconds from the first sample to the end of the last (gaps included)."""
        return self.pieces[-1].end(self.fs) - self.pieces[0].t0 if self.pieces else 0.0

    def trimmed(self, seconds):
        """The pieces cut to the ``seconds`` after the first sample (whole pieces beyond dropped)."""
        if not self.pieces:
            return []
        stop = self.pieces[0].t0 + seconds
        out = []
        for p in self.pieces:
            if p.t0 >= stop - 0.5 / self.fs:
                break
            keep = min(p.n, int(round((stop - p.t0) * self.fs)))
            out.append((p.t0, p.samples()[:keep]))
        return out
