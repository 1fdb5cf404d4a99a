"""The controller, the amplifier and the lock-loss rule (the config's ``rf:`` section), and the discrete loop they make.

The defaults live in the config schema (``benchfit schema --markdown``, docs/config.md); docs/rf_loop.md says where
they come from. :func:`problems` lists what is physically wrong with a set of settings for a cavity (the config
loader turns each into a one-line error naming the key).
"""

import math
from dataclasses import dataclass

from benchfit.errors import InputError
from benchfit.rfloop import cavity as cav

#: the longest loop delay accepted, in loop steps (the ring buffer of the delayed field)
MAX_DELAY_STEPS = 1000


@dataclass(frozen=True)
class LoopSettings:
    """The ``rf:`` section, validated (see the schema for each key's meaning and unit)."""

    amplifier_max_w: float
    kp: float
    ki: float  # 1/s: u = 1 + K_p e + K_i integral(e dt)
    loop_delay_s: float
    loop_sample_rate_hz: float
    lock_phase_deg: float
    lock_amplitude_rel: float
    hold_s: float
    lorentz_hz_per_mv2: float
    loaded_q_range: tuple  # (lo, hi)
    loaded_q_points: int

    @classmethod
    def from_settings(cls, rf, operating_loaded_q=None):
        """From the validated ``rf`` dict; ``loaded_q_range`` defaults to a factor 4 either side of the operating Q."""
        lock = rf.get("lock_loss") or {}
        qr = rf.get("loaded_q_range")
        if qr is None:
            if operating_loaded_q is None:
                raise InputError("rf.loaded_q_range is needed when the cavity has no operating_loaded_q")
            qr = (operating_loaded_q / 4.0, operating_loaded_q * 4.0)
        return cls(amplifier_max_w=float(rf["amplifier_max_w"]), kp=float(rf["kp"]), ki=float(rf["ki"]),
                   loop_delay_s=float(rf["loop_delay_s"]), loop_sample_rate_hz=float(rf["loop_sample_rate_hz"]),
                   lock_phase_deg=float(lock["phase_deg"]), lock_amplitude_rel=float(lock["amplitude_rel"]),
                   hold_s=float(lock["hold_s"]), lorentz_hz_per_mv2=float(rf["lorentz_hz_per_mv2"]),
                   loaded_q_range=(float(qr[0]), float(qr[1])), loaded_q_points=int(rf["loaded_q_points"]))

    def to_dict(self):
        return {"amplifier_max_w": self.amplifier_max_w, "kp": self.kp, "ki": self.ki,
                "loop_delay_s": self.loop_delay_s, "loop_sample_rate_hz": self.loop_sample_rate_hz,
                "lock_loss": {"phase_deg": self.lock_phase_deg, "amplitude_rel": self.lock_amplitude_rel,
                              "hold_s": self.hold_s},
                "lorentz_hz_per_mv2": self.lorentz_hz_per_mv2, "loaded_q_range": list(self.loaded_q_range),
                "loaded_q_points": self.loaded_q_points}


@dataclass(frozen=True)
class RFCavity:
    """What the loop needs of the cavity: its frequency, set point, R/Q and Q0."""

    f_r_hz: float
    v_acc_v: float
    r_over_q_ohm: float
    q0: float

    def dissipation_w(self):
        return cav.cavity_dissipation_w(self.v_acc_v, self.r_over_q_ohm, self.q0)


def from_campaign(settings, rf_settings=None):
    """(RFCavity, LoopSettings) of a validated campaign's settings dict (``rf_settings``: an rf dict in place of its
    own): Q0 from ``cavity.q0`` or its dissipation, the loaded Q range around the operating loaded Q
    (``microphonics.loaded_q``, else ``cavity.operating_loaded_q``). The config loader and the operation stage both
    read them here."""
    from benchfit.projection.rf import q0_of

    c = settings["cavity"]
    q0 = q0_of(c)
    q_op = (settings.get("microphonics") or {}).get("loaded_q") or c["operating_loaded_q"]
    rf = rf_settings if rf_settings is not None else settings["rf"]
    return (RFCavity(c["f_r_hz"], c["v_acc_v"], c["r_over_q_ohm"], float(q0)),
            LoopSettings.from_settings(rf, q_op))


@dataclass(frozen=True)
class Loop:
    """The discrete loop at one loaded Q, for detuning sampled at ``fs_det``: what the kernel takes."""

    loaded_q: float
    w_half: float  # rad/s
    p1_w: float  # forward power of |u| = 1
    kp: float
    ki: float
    dt: float  # loop step (s)
    m: int  # loop steps per detuning sample
    delay_steps: int
    u_max: float  # the amplifier's limit on |u|
    lfd: float  # rad/s per unit of (|V|^2 - 1)
    fs_det: float

    @property
    def amplifier_max_w(self):
        return self.u_max**2 * self.p1_w


def make_loop(rfc: RFCavity, s: LoopSettings, loaded_q, fs_det, amplifier_max_w=None):
    """The discrete loop: loop steps per detuning sample m = round(loop rate / fs_det) (at least 1; the step is
    1 / (m fs_det)), the delay rounded to whole steps, the amplifier limit as a drive (default ``s``'s)."""
    if not (fs_det > 0 and math.isfinite(fs_det)):
        raise InputError(f"the detuning sample rate must be > 0, got {fs_det!r}")
    m = max(1, int(round(s.loop_sample_rate_hz / fs_det)))
    dt = 1.0 / (m * fs_det)
    p1 = float(cav.unit_power_w(rfc.v_acc_v, rfc.r_over_q_ohm, rfc.q0, loaded_q))
    pmax = s.amplifier_max_w if amplifier_max_w is None else amplifier_max_w
    lfd = -2.0 * math.pi * s.lorentz_hz_per_mv2 * (rfc.v_acc_v / 1e6) ** 2
    return Loop(loaded_q=float(loaded_q), w_half=float(cav.half_bandwidth_rad_s(rfc.f_r_hz, loaded_q)), p1_w=p1,
                kp=s.kp, ki=s.ki, dt=dt, m=m, delay_steps=int(round(s.loop_delay_s / dt)),
                u_max=math.sqrt(max(pmax, 0.0) / p1), lfd=lfd, fs_det=float(fs_det))


def problems(rfc: RFCavity, s: LoopSettings):
    """What is physically wrong with these settings for this cavity: [(key, message)], empty when nothing is."""
    out = []
    if s.kp < 0:
        out.append(("kp", f"expected a proportional gain >= 0, got {s.kp:g}"))
    if s.ki < 0:
        out.append(("ki", f"expected an integral gain >= 0 (1/s), got {s.ki:g}"))
    dt = 1.0 / s.loop_sample_rate_hz
    if s.loop_delay_s > MAX_DELAY_STEPS * dt:
        out.append(("loop_delay_s", f"{s.loop_delay_s:g} s is longer than {MAX_DELAY_STEPS} loop samples "
                    f"({MAX_DELAY_STEPS * dt:g} s at {s.loop_sample_rate_hz:g} Hz): expected the LLRF latency, "
                    "a few microseconds"))
    p_cav = rfc.dissipation_w()
    if s.amplifier_max_w <= p_cav:
        out.append(("amplifier_max_w", f"{s.amplifier_max_w:g} W is not above the cavity's own dissipation at the "
                    f"set point ({p_cav:.4g} W at {rfc.v_acc_v:g} V): no coupling holds the field"))
    lo, hi = s.loaded_q_range
    if not (0 < lo <= hi):
        out.append(("loaded_q_range", f"expected [low, high] with 0 < low <= high, got [{lo:g}, {hi:g}]"))
    elif hi >= rfc.q0:
        out.append(("loaded_q_range", f"a loaded Q of {hi:g} is not below the cavity's Q0 ({rfc.q0:.4g}): the "
                    "coupler can only lower Q (Q_L = Q0 / (1 + beta), beta > 0)"))
    if out or s.kp < 0:
        return out
    # the loop must be stable at every loaded Q it is run at (the widest bandwidth is the hardest)
    w_half = float(cav.half_bandwidth_rad_s(rfc.f_r_hz, lo))
    d = int(round(s.loop_delay_s / dt))
    if not cav.loop_is_stable(w_half, s.kp, s.ki, dt, d):
        out.append(("kp", f"the loop is unstable at loaded Q {lo:g} (half-bandwidth {w_half / (2 * math.pi):.3g} "
                    f"Hz) with kp {s.kp:g}, ki {s.ki:g} 1/s, a {d}-step delay at {s.loop_sample_rate_hz:g} Hz: "
                    "lower the gains or raise the loop rate"))
    return out
