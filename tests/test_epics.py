"""``benchfit acquire`` against a real Channel Access server: the soft IOC (``benchfit serve-ioc``, caproto's server)
in its own process on the loopback interface, serving the example campaign's stuck record (cav1) and the one its
damper slips in (cav4), 1 kHz, 1000-sample buffers. Every client and server here is told to stay on 127.0.0.1
(benchfit.epics.network): no search, beacon or repeater packet leaves the machine."""

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from benchfit.cli import main
from benchfit.epics.buffers import BufferJoiner
from benchfit.epics.network import LOOPBACK, is_loopback_only, loopback_environment

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "bench_configs" / "example_106mhz.yaml"
SOURCE = {n: ROOT / "bench_configs" / "example_106mhz" / f"online_{n}.tsv" for n in ("cav1", "cav4")}
SPEED = 20  # buffers posted 20 times faster than real time (their timestamps stay the record's)


@pytest.fixture
def loopback(monkeypatch):
    """This process's Channel Access environment on the loopback interface, with ports of its own; asserted
    before any client or server starts."""
    env = loopback_environment()
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    assert is_loopback_only() and all(os.environ[k] == v for k, v in LOOPBACK.items())
    assert os.environ["EPICS_CA_ADDR_LIST"] == "127.0.0.1" and os.environ["EPICS_CA_AUTO_ADDR_LIST"] == "NO"
    assert os.environ["EPICS_CAS_INTF_ADDR_LIST"] == "127.0.0.1"
    return env


#: how long an IOC may take to say it serves (it starts a Python process and reads the campaign)
START_TIMEOUT_S = 120


class _PortTaken(Exception):
    pass


class _Ioc:
    def __init__(self, env, *extra, seconds=60):
        assert is_loopback_only(env), "the IOC must be told to stay on the loopback interface"
        self.proc = subprocess.Popen([sys.executable, "-m", "benchfit.cli", "serve-ioc", str(EXAMPLE), "--prefix",
                                      "T", "--seconds", str(seconds), "--speed", str(SPEED), *extra],
                                     env={**os.environ, **env}, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     text=True)
        # the IOC says when it serves; a test never waits for it without end
        ready, _, _ = select.select([self.proc.stderr], [], [], START_TIMEOUT_S)
        if not ready:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f"the IOC said nothing in {START_TIMEOUT_S} s")
        line = self.proc.stderr.readline()
        if "could not start" in line:  # a port taken since it was chosen free (by another test's process)
            self.proc.wait()
            self.proc.stderr.close()
            raise _PortTaken(line)
        assert "serving 16 PVs on 127.0.0.1:" in line, line + self.proc.stderr.read()

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stderr.close()


@pytest.fixture
def ioc(loopback, monkeypatch):
    """Start an IOC with the test's loopback environment; where its port was taken meanwhile (ports are chosen free
    before the IOC binds them), again on new ports, the client's environment moved with it."""
    started = []

    def start(*extra, seconds=60):
        for attempt in range(3):
            try:
                started.append(_Ioc(loopback, *extra, seconds=seconds))
                return started[-1]
            except _PortTaken:
                if attempt == 2:
                    raise
                loopback.update(loopback_environment())
                for k, v in loopback.items():
                    monkeypatch.setenv(k, v)

    yield start
    for i in started:
        i.stop()


def _acquire(out, *extra, pvs=("T:cav1:PHASE_ERR", "T:cav4:PHASE_ERR"), seconds="60"):
    args = ["acquire", *[a for pv in pvs for a in ("--pv", pv)], "--seconds", seconds, "--out", str(out),
            "--quiet", *extra]
    return main(args)


def _read(path):
    with h5py.File(path, "r") as f:
        ds = f["phase_v"]
        return ds[()], dict(ds.attrs)


def _mic_json(capsys, *args):
    capsys.readouterr()
    assert main(["microphonics", *map(str, args), "--k-v-per-rad", "1", "--loaded-q", "5e6", "--f-r", "106e6",
                 "--json", "--quiet"]) == 0
    return json.loads(capsys.readouterr().out)


def test_acquired_records_equal_the_served_samples(ioc, tmp_path, capsys):
    """The whole of both records (60 s), joined from 60 buffers each: exactly the served samples, with the PV's
    name, units, timestamps and the rate as attributes; microphonics gives the numbers of the source files."""
    ioc("--wait-for-client")
    out = tmp_path / "acq"
    assert _acquire(out, "--rate-pv", "T:cav1:RATE", "--k-pv", "T:cav1:K") == 0
    files = {n: out / f"T_{n}_PHASE_ERR.h5" for n in SOURCE}
    for name, src in SOURCE.items():
        x, attrs = _read(files[name])
        np.testing.assert_array_equal(x, np.loadtxt(src))
        assert attrs["sample_rate_hz"] == 1000.0 and attrs["pv"] == f"T:{name}:PHASE_ERR" and attrs["egu"] == "V"
        assert attrs["k_v_per_rad"] == 1.0 and not attrs["incomplete"] and json.loads(attrs["gaps"]) == []
        assert attrs["server"].startswith("127.0.0.1:") and attrs["host"]
        assert attrs["last_timestamp"] - attrs["first_timestamp"] == pytest.approx(59.999, abs=1e-6)
    acquired = _mic_json(capsys, *files.values())
    for rec in acquired:
        name = rec["name"].split("_")[1]
        [source] = _mic_json(capsys, SOURCE[name], "--sample-rate", "1000")
        for key in ("rms_hz", "sigma_hz", "p99_hz", "p999_hz", "peak_hz", "gaussianity", "peaks"):
            assert rec[key] == source[key], key
    # the fragment is a campaign's microphonics section as it stands: a campaign beside it validates
    import yaml

    frag = yaml.safe_load((out / "survey.yaml").read_text())["microphonics"]
    assert frag["k_v_per_rad"] == 1.0 and [r["file"] for r in frag["records"]] == [f.name for f in files.values()]
    from tests.conftest import _copy_example

    cfg = _copy_example(tmp_path)
    head, _, tail = cfg.read_text().partition("microphonics:")
    _, _, rest = tail.partition("\ntruth:")
    section = "microphonics:\n  k_v_per_rad: 1.0\n  records:\n" + "".join(
        f"    - name: {r['name']}\n      file: acq/{r['file']}\n" for r in frag["records"])
    cfg.write_text(head + section + "\ntruth:" + rest)
    capsys.readouterr()
    assert main(["validate", str(cfg)]) == 0, capsys.readouterr().err


def test_a_dropped_buffer_is_a_gap_at_its_time_and_splits_the_record(ioc, tmp_path, capsys):
    ioc("--wait-for-client", "--drop", "12")
    out = tmp_path / "acq"
    assert _acquire(out, "--sample-rate-hz", "1000", pvs=("T:cav1:PHASE_ERR",), seconds="30") == 0
    err = capsys.readouterr().err
    assert "T:cav1:PHASE_ERR: a gap at" in err and "12 s into the record" in err and "split" in err
    src = np.loadtxt(SOURCE["cav1"])
    a, attrs_a = _read(out / "T_cav1_PHASE_ERR_part1.h5")
    b, attrs_b = _read(out / "T_cav1_PHASE_ERR_part2.h5")
    np.testing.assert_array_equal(a, src[:12000])  # buffers 0-11
    np.testing.assert_array_equal(b, src[13000:30000])  # from buffer 13 to the 30 s asked for; 12 is missing
    [gap] = json.loads(attrs_a["gaps"])
    assert gap["time"] == pytest.approx(attrs_a["first_timestamp"] + 12.0, abs=1e-6)
    assert gap["missing_s"] == pytest.approx(1.0, abs=1e-6)
    assert attrs_b["first_timestamp"] == pytest.approx(attrs_a["first_timestamp"] + 13.0, abs=1e-6)


def test_no_gaps_exits_1_naming_the_gap(ioc, tmp_path, capsys):
    ioc("--wait-for-client", "--drop", "3")
    out = tmp_path / "acq"
    assert _acquire(out, "--sample-rate-hz", "1000", "--no-gaps", pvs=("T:cav1:PHASE_ERR",), seconds="10") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "incomplete: a gap at" in err[0] and "--no-gaps" in err[0], err
    x, attrs = _read(out / "T_cav1_PHASE_ERR.h5")
    np.testing.assert_array_equal(x, np.loadtxt(SOURCE["cav1"])[:3000])
    assert attrs["incomplete"] and "--no-gaps" in attrs["incomplete_because"]


def test_a_pv_that_does_not_connect_is_one_line_exit_2(loopback, tmp_path, capsys):
    t0 = time.monotonic()
    assert _acquire(tmp_path / "acq", "--sample-rate-hz", "1000", "--timeout", "1", pvs=("NOBODY:PHASE_ERR",)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "NOBODY:PHASE_ERR did not connect within 1 s" in err[0], err
    assert time.monotonic() - t0 < 10 and not (tmp_path / "acq").exists()


def test_a_pv_that_is_not_numeric_is_one_line_exit_2(ioc, tmp_path, capsys):
    ioc()
    assert _acquire(tmp_path / "acq", "--sample-rate-hz", "1000", pvs=("T:cav1:DESC",)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "T:cav1:DESC is of type STRING, not numeric" in err[0], err
    assert not (tmp_path / "acq").exists()


def test_a_disconnect_keeps_the_record_so_far_flagged_incomplete(ioc, tmp_path, capsys):
    """The IOC stops (a real process, ended) during the acquisition: what was recorded is kept, named incomplete,
    exit 1."""
    server = ioc("--wait-for-client", seconds=2.0)  # 2 s of wall time at 20x: about 40 s of the record
    out = tmp_path / "acq"
    assert _acquire(out, "--sample-rate-hz", "1000", "--timeout", "3", pvs=("T:cav1:PHASE_ERR",)) == 1
    server.proc.wait(timeout=10)
    err = capsys.readouterr().err
    assert "T:cav1:PHASE_ERR: incomplete:" in err and ("disconnected" in err or "stalled" in err), err
    x, attrs = _read(out / "T_cav1_PHASE_ERR.h5")
    assert attrs["incomplete"] and 5000 < x.size < 60000
    np.testing.assert_array_equal(x, np.loadtxt(SOURCE["cav1"])[: x.size])
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def _default_sigint():
    # a suite started in the background inherits SIGINT ignored: give the command what a terminal gives it
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_writes_the_record_so_far_and_leaves_nothing_half_written(ioc, tmp_path, sig):
    """SIGTERM, or Ctrl-C: the record so far is written and closed, flagged incomplete, exit 1."""
    ioc("--wait-for-client", "--speed", "1")  # real time: the acquisition is caught in its middle
    out = tmp_path / "acq"
    proc = subprocess.Popen([sys.executable, "-m", "benchfit.cli", "acquire", "--pv", "T:cav1:PHASE_ERR", "--seconds",
                             "60", "--out", str(out), "--sample-rate-hz", "1000", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint)
    time.sleep(4.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 1 and "interrupted" in err and "Traceback" not in err, err
    x, attrs = _read(out / "T_cav1_PHASE_ERR.h5")
    assert attrs["incomplete"] and attrs["incomplete_because"] == "interrupted" and 1000 <= x.size < 10000
    np.testing.assert_array_equal(x, np.loadtxt(SOURCE["cav1"])[: x.size])
    assert sorted(p.name for p in out.iterdir()) == ["T_cav1_PHASE_ERR.h5", "survey.yaml"]


# -- the joining on its own (no network) --------------------------------------------------------------------------

def test_buffers_joined_and_split():
    j = BufferJoiner(1000.0)
    buf = [np.arange(k * 100, (k + 1) * 100, dtype=float) for k in range(6)]
    assert j.add(10.0, buf[0]) == "first"
    assert j.add(10.1, buf[1]) == "joined"
    assert j.add(10.1, buf[1]) == "duplicate"  # the same buffer notified twice
    assert j.add(10.3, buf[3]) == "gap"  # buffer 2 missed
    assert j.add(10.4, buf[3]) == "gap"  # the same samples under a new timestamp: repeated
    assert j.add(10.5, buf[5]) == "joined"
    assert [p.n for p in j.pieces] == [200, 100, 200] and j.duplicates == 1
    assert [round(g["time"], 6) for g in j.gaps] == [10.2, 10.4]
    assert "missing" in j.gaps[0]["reason"] and "repeated" in j.gaps[1]["reason"]
    assert [x.size for _, x in j.trimmed(0.45)] == [200, 100, 50]


def test_the_disconnect_race_inside_caproto_is_not_an_acquisition_failure():
    """caproto's search-retry thread may send on the socket its disconnect just closed: that EBADF, in that thread
    during our disconnect, is swallowed; another thread's exception still reaches the excepthook."""
    import threading

    from caproto._utils import CaprotoNetworkError

    from benchfit.epics.acquire import _disconnect

    seen = []

    class FakeContext:
        def __init__(self, name, exc):
            self.name, self.exc = name, exc

        def disconnect(self):
            def boom():
                raise self.exc

            th = threading.Thread(target=boom, name=self.name)
            th.start()
            th.join()

    previous = threading.excepthook
    threading.excepthook = lambda args: seen.append((args.thread.name, type(args.exc_value).__name__))
    try:
        _disconnect(FakeContext("retry", CaprotoNetworkError("[Errno 9] Bad file descriptor while sending 56 bytes")))
        assert seen == []
        _disconnect(FakeContext("retry", ValueError("something else")))
        _disconnect(FakeContext("worker", CaprotoNetworkError("[Errno 9] Bad file descriptor")))
        assert seen == [("retry", "ValueError"), ("worker", "CaprotoNetworkError")]
    finally:
        threading.excepthook = previous


def test_an_ioc_whose_port_is_taken_says_so_in_one_line_and_exits_2(loopback):
    """A port chosen free can be taken by another process before the IOC binds it: the IOC then exits with one line
    naming the port (it used to wait for its server without end, and so did the test that started it)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", int(loopback["EPICS_CA_SERVER_PORT"])))
        done = subprocess.run([sys.executable, "-m", "benchfit.cli", "serve-ioc", str(EXAMPLE), "--prefix", "T",
                               "--seconds", "5"], env={**os.environ, **loopback}, capture_output=True, text=True,
                              timeout=START_TIMEOUT_S)
    assert done.returncode == 2
    [line] = done.stderr.strip().splitlines()
    assert "could not start" in line and f"EPICS_CA_SERVER_PORT {loopback['EPICS_CA_SERVER_PORT']}" in line
    assert "Address already in use" in line


def test_the_tests_ioc_moves_to_new_ports_when_its_own_is_taken(ioc, loopback, tmp_path):
    """The harness above: a port taken before the IOC binds it, and the IOC starts on new ports, the client's
    environment with it (an acquisition reads the served record)."""
    import socket

    old = loopback["EPICS_CA_SERVER_PORT"]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", int(old)))
        ioc("--wait-for-client")
        assert str(taken.getsockname()[1]) == old
    assert loopback["EPICS_CA_SERVER_PORT"] != old
    assert os.environ["EPICS_CA_SERVER_PORT"] == loopback["EPICS_CA_SERVER_PORT"] and is_loopback_only()
    assert _acquire(tmp_path / "acq", "--sample-rate-hz", "1000", pvs=("T:cav1:PHASE_ERR",), seconds="5") == 0
    x, _ = _read(tmp_path / "acq" / "T_cav1_PHASE_ERR.h5")
    np.testing.assert_array_equal(x, np.loadtxt(SOURCE["cav1"])[:5000])
