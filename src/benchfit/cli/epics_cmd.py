"""``benchfit acquire`` (online records from EPICS Channel Access) and ``benchfit serve-ioc`` (a soft IOC that
serves a campaign's records, for tests and demos)."""

import sys

from benchfit.cli.common import bounded_float, bounded_int


def register(sub):
    p = sub.add_parser("acquire", help="record waveform PVs over EPICS Channel Access into HDF5 records "
                                       "(and a survey.yaml fragment) that microphonics and campaigns read")
    p.add_argument("--pv", action="append", required=True, metavar="NAME",
                   help="a waveform PV of the tuner-loop phase error (repeat for several)")
    p.add_argument("--seconds", type=bounded_float(0.0, 86400.0, low_inclusive=False), required=True,
                   help="record time to acquire per PV")
    p.add_argument("--out", required=True, help="folder for the records")
    rate = p.add_mutually_exclusive_group(required=True)
    rate.add_argument("--sample-rate-hz", type=bounded_float(0.0, 1.0e9, low_inclusive=False),
                      help="samples per second of the waveforms")
    rate.add_argument("--rate-pv", metavar="NAME", help="a PV holding the sample rate (Hz)")
    k = p.add_mutually_exclusive_group()
    k.add_argument("--k-v-per-rad", type=bounded_float(-1.0e6, 1.0e6), help="phase-detector slope, stored with "
                   "the records and in survey.yaml")
    k.add_argument("--k-pv", metavar="NAME", help="a PV holding the detector slope (V/rad)")
    p.add_argument("--timeout", type=bounded_float(0.0, 600.0, low_inclusive=False), default=5.0,
                   help="seconds to connect, and without a buffer before a PV counts as stalled (default 5)")
    p.add_argument("--no-gaps", action="store_true", help="stop at a PV's first gap instead of splitting the "
                   "record there (exit 1)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=acquire)

    p = sub.add_parser("serve-ioc", help="serve a campaign's online records as waveform PVs on the loopback "
                                         "interface (a soft IOC for tests and demos)")
    p.add_argument("config", metavar="CONFIG", help="a campaign whose microphonics.records are served")
    p.add_argument("--prefix", required=True, help="PV prefix: P:<record>:PHASE_ERR, P:<record>:RATE, P:<record>:K")
    p.add_argument("--seconds", type=bounded_float(0.0, 1.0e6, low_inclusive=False), default=None,
                   help="stop after this many seconds (default: until interrupted)")
    p.add_argument("--buffer", type=bounded_int(1, 1_000_000), default=1000, help="samples a buffer (default 1000)")
    p.add_argument("--speed", type=bounded_float(0.0, 1000.0, low_inclusive=False), default=1.0,
                   help="post the buffers this many times faster than real time (timestamps stay the record's)")
    p.add_argument("--drop", type=bounded_int(1, 10**9), nargs="+", default=[], metavar="K",
                   help="skip these buffers (0 is the first, always served): a gap, to test an acquisition")
    p.add_argument("--wait-for-client", action="store_true", help="hold each record at its first buffer until "
                   "its PV has a subscriber (an acquisition of the record's length then gets it exactly)")
    p.set_defaults(handler=serve_ioc)


def acquire(args):
    from benchfit.cli import Terminated
    from benchfit.epics.acquire import acquire as record
    from benchfit.epics.acquire import when
    from benchfit.progress import progress_callback

    def warn(text):
        sys.stderr.write(f"benchfit acquire: warning: {text}\n")

    try:
        res = record(args.pv, args.seconds, args.out, sample_rate_hz=args.sample_rate_hz, rate_pv=args.rate_pv,
                     k_v_per_rad=args.k_v_per_rad, k_pv=args.k_pv, timeout=args.timeout, no_gaps=args.no_gaps,
                     progress=progress_callback("acquire (s x 10)", args.quiet), warn=warn)
    except (KeyboardInterrupt, Terminated) as exc:
        res = getattr(exc, "acquired", None)
        kept = ", ".join(str(f) for r in (res.records if res else []) for f in r.files) or "nothing"
        sys.stderr.write(f"benchfit acquire: interrupted: the records so far are kept, flagged incomplete: "
                         f"{kept}\n")
        return 1
    for r in res.records:
        for g in r.joiner.gaps:
            if not args.no_gaps:
                warn(f"{r.pv}: a gap at {when(g['time'])} ({g['after_samples'] / r.sample_rate_hz:.4g} s into the "
                     f"record): {g['reason']}; the record is split there")
        if r.incomplete:
            sys.stderr.write(f"benchfit acquire: {r.pv}: incomplete: {r.reason}; kept "
                             f"{', '.join(str(f) for f in r.files) or 'nothing'}\n")
    for r in res.records:
        for f in r.files:
            print(f)
    if res.fragment:
        print(res.fragment)
    return 0 if res.complete else 1


def serve_ioc(args):
    from benchfit.epics.ioc import campaign_records, serve

    serve(campaign_records(args.config), args.prefix, seconds=args.seconds, speed=args.speed, buffer=args.buffer,
          drop=args.drop, wait_for_client=args.wait_for_client)
    return 0
