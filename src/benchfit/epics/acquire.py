"""``benchfit acquire``: waveform PVs over Channel Access (caproto's threading client) joined into records.

Each PV is subscribed to (DBR_TIME: the samples and the EPICS timestamp of each buffer); successive buffers are
joined by :class:`~benchfit.epics.buffers.BufferJoiner`, which splits the record at every missed or repeated
buffer, until the requested seconds of record time are covered. The records are written as HDF5
(:mod:`~benchfit.epics.files`) with a ``survey.yaml`` fragment. A PV that does not connect, or is not numeric, is
refused before anything is recorded; a disconnect, a stall (no buffer for a while) or an interruption keeps what
was recorded, flagged incomplete. The client honours the caller's EPICS environment (``EPICS_CA_ADDR_LIST`` and
the rest).
"""

import os
import queue
import time
from dataclasses import dataclass, field
from pathlib import Path

from benchfit.epics.buffers import BufferJoiner
from benchfit.epics.files import file_stem, write_fragment, write_record
from benchfit.errors import InputError, ParameterError

#: with no buffer from a PV for this many buffer lengths (and at least the connection timeout), it has stalled
STALL_BUFFERS = 5


@dataclass
class Acquired:
    """One PV's acquisition: its joined pieces, gaps, and whether it covers the requested time."""

    pv: str
    egu: str
    sample_rate_hz: float
    scalar: bool
    joiner: BufferJoiner
    incomplete: bool = False
    reason: str = ""
    server: str = ""
    files: list = field(default_factory=list)
    done: bool = False


@dataclass
class Acquisition:
    """What ``acquire`` recorded: a :class:`Acquired` per PV, the folder, the fragment and the K used."""

    records: list
    out_dir: Path
    fragment: Path | None
    k_v_per_rad: float | None
    seconds: float
    interrupted: bool = False

    @property
    def complete(self):
        return all(not r.incomplete for r in self.records) and not self.interrupted


def _connect(ctx, names, timeout):
    from caproto import CaprotoTimeoutError

    pvs = ctx.get_pvs(*names, timeout=timeout)
    addr = os.environ.get("EPICS_CA_ADDR_LIST") or "the broadcast addresses"
    for pv in pvs:
        try:
            pv.wait_for_connection(timeout=timeout)
        except CaprotoTimeoutError:
            raise InputError(f"PV {pv.name} did not connect within {timeout:g} s (searched {addr})") from None
    return pvs


def _check_numeric(pv):
    from caproto import ChannelType

    kind = pv.channel.native_data_type
    if kind in (ChannelType.STRING, ChannelType.ENUM):
        raise InputError(f"PV {pv.name} is of type {kind.name}, not numeric: a phase-error record is numbers")


def _scalar_value(pv, what):
    value = pv.read().data
    try:
        v = float(value[0])
    except (TypeError, ValueError, IndexError):
        raise InputError(f"PV {pv.name} ({what}) is not a number: {value!r}") from None
    return v


def _units(pv):
    try:
        units = pv.read(data_type="control").metadata.units
    except Exception:  # noqa: BLE001 - a PV without control metadata has no units, that is all
        return ""
    return units.decode("latin-1") if isinstance(units, bytes) else str(units or "")


def _server(pv):
    """host:port of the server the PV's channel is on ("" where caproto does not say)."""
    try:
        host, port = pv.circuit_manager.circuit.address
    except (AttributeError, TypeError, ValueError):
        return ""
    return f"{host}:{port}"


def acquire(pvs, seconds, out_dir, *, sample_rate_hz=None, rate_pv=None, k_v_per_rad=None, k_pv=None,
            timeout=5.0, no_gaps=False, progress=None, warn=None):
    """Record ``seconds`` of each PV in ``pvs`` into ``out_dir``; returns an :class:`Acquisition`.

    Raises
    ------
    InputError
        A PV that does not connect within ``timeout``, or that is not numeric (nothing is recorded).
    KeyboardInterrupt, SIGTERM's exception
        Re-raised after the record so far is written, flagged incomplete; the exception carries the
        :class:`Acquisition` as ``acquired``.
    """
    if not pvs:
        raise ParameterError("--pv: give at least one PV")
    if len(set(pvs)) != len(pvs):
        raise ParameterError("--pv: each PV once")
    if (sample_rate_hz is None) == (rate_pv is None):
        raise ParameterError("give the sample rate: --sample-rate-hz R or --rate-pv NAME (one of them)")
    if k_v_per_rad is not None and k_pv is not None:
        raise ParameterError("give the detector slope once: --k-v-per-rad K or --k-pv NAME")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ParameterError(f"--out {out_dir}: exists and is not a directory")
    from caproto.threading.client import Context

    ctx = Context()
    try:
        extra = [n for n in (rate_pv, k_pv) if n]
        connected = _connect(ctx, list(pvs) + extra, timeout)
        by_name = dict(zip(list(pvs) + extra, connected, strict=True))
        if rate_pv:
            sample_rate_hz = _scalar_value(by_name[rate_pv], "the sample rate")
        if not (sample_rate_hz and sample_rate_hz > 0):
            raise InputError(f"the sample rate {sample_rate_hz!r} Hz is not a sample rate")
        if k_pv:
            k_v_per_rad = _scalar_value(by_name[k_pv], "the detector slope")
        records = []
        for name in pvs:
            pv = by_name[name]
            _check_numeric(pv)
            scalar = pv.channel.native_data_count == 1
            if scalar and warn:
                warn(f"PV {name} is a scalar: one sample per update at {sample_rate_hz:g} Hz is too slow for a "
                     f"mechanical mode above {sample_rate_hz / 2:g} Hz")
            records.append(Acquired(name, _units(pv), float(sample_rate_hz), scalar, BufferJoiner(sample_rate_hz),
                                    server=_server(pv)))
        result = Acquisition(records, out_dir, None, k_v_per_rad, float(seconds))
        try:
            _record(by_name, result, timeout, no_gaps, progress)
        except BaseException as exc:  # Ctrl-C, SIGTERM: what was recorded is kept, flagged
            result.interrupted = True
            for r in result.records:
                if not r.done:
                    r.incomplete, r.reason = True, "interrupted"
            _write(result)
            exc.acquired = result
            raise
        _write(result)
        return result
    finally:
        _disconnect(ctx)


def _disconnect(ctx):
    """Disconnect the Channel Access context. Inside caproto, the broadcaster's search-retry thread can send on the
    UDP socket its own disconnect has just closed (it reads the socket, the disconnect closes it, the send fails
    with EBADF): that error, raised in that thread while this disconnect joins it, is the shutdown's own race, not
    a failure of the acquisition, and is not passed on. Any other thread's exception is."""
    import threading

    from caproto._utils import CaprotoNetworkError

    previous = threading.excepthook

    def hook(args):
        if (args.thread is not None and args.thread.name == "retry"
                and isinstance(args.exc_value, CaprotoNetworkError) and "Bad file descriptor" in str(args.exc_value)):
            return
        previous(args)

    threading.excepthook = hook
    try:
        ctx.disconnect()
    finally:
        threading.excepthook = previous


def _record(by_name, result, timeout, no_gaps, progress):
    items = queue.Queue()
    keep = []  # caproto holds callbacks weakly: these must live as long as the subscriptions
    subs = []
    for r in result.records:
        pv = by_name[r.pv]

        def on_data(sub, response, name=r.pv):
            items.put((name, "data", response.metadata.timestamp, response.data))

        def on_state(pv_, state, name=r.pv):
            if state == "disconnected":
                items.put((name, "disconnected", time.time(), None))

        keep += [on_data, on_state]
        pv.connection_state_callback.add_callback(on_state)
        sub = pv.subscribe(data_type="time")
        sub.add_callback(on_data)
        subs.append(sub)
    recs = {r.pv: r for r in result.records}
    last_seen = {r.pv: time.monotonic() for r in result.records}
    buffer_s = {r.pv: None for r in result.records}
    try:
        while not all(r.done for r in result.records):
            try:
                name, kind, ts, data = items.get(timeout=0.2)
            except queue.Empty:
                name = None
            now = time.monotonic()
            for r in result.records:  # stalls: no buffer for several buffer lengths
                if r.done:
                    continue
                limit = max(timeout, STALL_BUFFERS * (buffer_s[r.pv] or 0.0))
                if now - last_seen[r.pv] > limit:
                    r.done, r.incomplete = True, True
                    r.reason = f"no buffer for {now - last_seen[r.pv]:.3g} s (the PV stalled)"
            if name is None or recs[name].done:
                continue
            r = recs[name]
            if kind == "disconnected":
                r.done, r.incomplete = True, True
                r.reason = f"disconnected after {r.joiner.span():.3g} s of record"
                continue
            last_seen[name] = now
            buffer_s[name] = len(data) / r.sample_rate_hz
            what = r.joiner.add(ts, data)
            if what == "gap" and no_gaps:
                g = r.joiner.gaps[-1]
                r.done, r.incomplete = True, True
                r.reason = f"a gap at {when(g['time'])}: {g['reason']} (--no-gaps)"
                r.joiner.pieces.pop()  # nothing after the gap
                continue
            if r.joiner.span() >= result.seconds:
                r.done = True
            if progress:
                progress(int(10 * min(min(x.joiner.span() for x in result.records), result.seconds)),
                         int(10 * result.seconds))
    finally:
        for sub in subs:
            try:
                sub.clear()
            except Exception:  # noqa: BLE001 - a subscription of a circuit already gone
                pass
        del keep


def when(t):
    """An EPICS time as local date and time to the millisecond."""
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t)) + f".{int((t % 1) * 1000):03d}"


def _write(result: Acquisition):
    """Every PV's pieces as HDF5 files and the survey.yaml fragment that lists them."""
    result.out_dir.mkdir(parents=True, exist_ok=True)
    listed = []
    for r in result.records:
        pieces = r.joiner.trimmed(result.seconds)
        stem = file_stem(r.pv)
        gaps = [{**g, "time_text": when(g["time"])} for g in r.joiner.gaps]
        for i, (t0, x) in enumerate(pieces, start=1):
            if x.size == 0:
                continue
            name = stem if len(pieces) == 1 else f"{stem}_part{i}"
            path = write_record(result.out_dir / f"{name}.h5", x, sample_rate_hz=r.sample_rate_hz, pv=r.pv,
                                egu=r.egu, t_first=t0, gaps=gaps, incomplete=r.incomplete, reason=r.reason,
                                k_v_per_rad=result.k_v_per_rad, server=r.server, piece=(i, len(pieces)))
            r.files.append(path)
            listed.append((name, path.name))
    if listed:
        result.fragment = write_fragment(result.out_dir, listed, result.k_v_per_rad,
                                         note=f"{result.seconds:g} s requested")
    return result


__all__ = ["Acquired", "Acquisition", "acquire", "when"]
