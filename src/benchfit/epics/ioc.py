"""A soft IOC serving a campaign's online records as an LLRF controller would: ``P:<record>:PHASE_ERR`` waveform
PVs (buffers of N samples at the record's rate, posted in real time, looping over the record, each stamped with
its first sample's time), ``P:<record>:RATE`` (Hz), ``P:<record>:K`` (V/rad) and ``P:<record>:DESC`` (a string),
with caproto's asyncio server on the loopback interface only (:mod:`benchfit.epics.network`). For tests and
demos: the whole chain - IOC -> ``benchfit acquire`` -> ``benchfit microphonics`` -> ``benchfit operate`` - on
one machine.

Buffer k of a record is stamped t0 + k N / fs (t0 the IOC's start); buffer 0 is the PV's value from the start.
``speed`` posts the buffers faster than real time (their timestamps stay the record's, so an acquisition sees
the record's own timing); ``wait_for_client`` holds each record at buffer 0 until its PV has a subscriber, so that
an acquisition of the record's length gets the record exactly; ``drop`` skips the buffers with these numbers, to
test gap handling.
"""

import asyncio
import math
import os
import re
import socket
import sys
import time

import numpy as np

from benchfit.epics.network import LOOPBACK
from benchfit.errors import ParameterError


def record_pv_base(prefix, name):
    """``P:<name>`` with the record's name made a valid PV name part."""
    return f"{prefix}:{re.sub(r'[^A-Za-z0-9_-]+', '_', name)}"


def campaign_records(config_path):
    """(name, detector volts, sample rate, K) of a campaign's online records, read and checked as a run reads them."""
    from benchfit.config import load_config
    from benchfit.ingest import read_table
    from benchfit.ingest.records import sample_rate

    cfg = load_config(config_path)
    mic = cfg.settings.get("microphonics")
    if not mic:
        raise ParameterError(f"{cfg.path}: no microphonics records to serve")
    out = []
    for rec in mic["records"]:
        table = read_table(cfg.tables[f"record_{rec['name']}"])
        out.append((rec["name"], table.column("phase_v"), sample_rate(table, rec), float(mic["k_v_per_rad"])))
    return out


def serve(records, prefix, *, seconds=None, speed=1.0, buffer=1000, drop=(), wait_for_client=False,
          announce=sys.stderr):
    """Serve ``records`` ((name, volts, fs, K) each) until ``seconds`` have passed (forever without)."""
    if not (speed > 0 and math.isfinite(speed)):
        raise ParameterError(f"--speed must be > 0, got {speed}")
    if buffer < 1:
        raise ParameterError(f"--buffer must be >= 1, got {buffer}")
    for k, v in LOOPBACK.items():  # this IOC is for tests and demos: loopback only, whatever the caller set
        if k.startswith("EPICS_CAS_"):
            os.environ[k] = v
    from caproto import ChannelDouble, ChannelString

    class Waveform(ChannelDouble):
        """A waveform that knows when it has its first subscriber."""

        subscribed = None

        async def subscribe(self, queue, sub_spec, sub):
            await super().subscribe(queue, sub_spec, sub)
            if self.subscribed is not None:
                self.subscribed.set()

    t_epics = time.time()
    pvdb, feeds = {}, []
    for name, volts, fs, k_v in records:
        base = record_pv_base(prefix, name)
        x = np.asarray(volts, dtype=float)
        wave = Waveform(value=np.take(x, np.arange(buffer), mode="wrap").tolist(), max_length=buffer, units="V",
                        timestamp=t_epics)
        pvdb[f"{base}:PHASE_ERR"] = wave
        pvdb[f"{base}:RATE"] = ChannelDouble(value=float(fs), units="Hz")
        pvdb[f"{base}:K"] = ChannelDouble(value=float(k_v), units="V/rad")
        pvdb[f"{base}:DESC"] = ChannelString(value=f"tuner-loop phase error of {name}"[:39])
        feeds.append((wave, x, float(fs)))
    asyncio.run(_serve(pvdb, feeds, seconds, speed, buffer, set(drop), wait_for_client, t_epics, announce))


async def _serve(pvdb, feeds, seconds, speed, buffer, drop, wait_for_client, t_epics, announce):
    from caproto.asyncio.server import Context

    sink = _beacon_sink()
    ctx = Context(pvdb, ["127.0.0.1"])
    started = asyncio.Event()

    async def hook(async_lib):
        started.set()

    server = asyncio.ensure_future(ctx.run(startup_hook=hook))
    ready = asyncio.ensure_future(started.wait())
    await asyncio.wait({server, ready}, return_when=asyncio.FIRST_COMPLETED)
    if not started.is_set():  # the server ended before serving (a port another process took since it was chosen)
        ready.cancel()
        if sink is not None:
            sink.close()
        exc = server.exception()
        port = os.environ.get("EPICS_CA_SERVER_PORT", "5064")
        raise ParameterError(f"the Channel Access server could not start on 127.0.0.1 (EPICS_CA_SERVER_PORT {port}): "
                             f"{exc if exc is not None else 'it ended without serving'}")
    for w, _, _ in feeds:
        w.subscribed = asyncio.Event() if wait_for_client else None
    tasks = [asyncio.ensure_future(_feed(w, x, fs, t_epics, speed, buffer, drop)) for w, x, fs in feeds]
    if announce is not None:
        announce.write(f"benchfit serve-ioc: serving {len(pvdb)} PVs on 127.0.0.1:{ctx.port}: "
                       f"{', '.join(sorted(pvdb))}\n")
        announce.flush()
    try:
        if seconds is None:
            await server
        else:
            await asyncio.sleep(seconds)
    finally:
        for t in (*tasks, server):
            t.cancel()
        await asyncio.gather(*tasks, server, return_exceptions=True)
        if sink is not None:
            sink.close()


async def _feed(wave, x, fs, t_epics, speed, buffer, drop):
    """Buffers 1, 2, ... of a record (buffer 0 is the PV's first value), from its first subscriber on when asked."""
    if wave.subscribed is not None:
        await wave.subscribed.wait()
    t_wall = time.monotonic()
    k = 1
    while True:
        due = t_wall + k * buffer / fs / speed
        await asyncio.sleep(max(0.0, due - time.monotonic()))
        if k not in drop:
            idx = np.arange(k * buffer, (k + 1) * buffer) % x.size
            await wave.write(x[idx], timestamp=t_epics + k * buffer / fs)
        k += 1


def _beacon_sink():
    """A socket on the beacon port that takes this server's beacons where no repeater listens (else each beacon
    is an error in the log); none when a repeater has the port."""
    port = int(os.environ.get("EPICS_CAS_BEACON_PORT", "5065"))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
    except OSError:
        s.close()
        return None
    s.setblocking(False)
    return s
