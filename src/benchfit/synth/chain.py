"""The bench measurement chain, forward (NOTES section 2), for synthetic campaigns.

drive V -> force F = kappa V -> tip displacement U -> detuning df = S U -> phase error
arctan(2 Q_L df / f_r) (Eq. 24) -> detector K dphi (+ offset) -> DSA line amplitude with a
relative noise and a noise floor (complex Gaussian, so the floor adds in quadrature).
"""

import math
from dataclasses import asdict, dataclass

import numpy as np

from benchfit.calibration.detuning import phase_error_rad
from benchfit.model import STANDARD_GRAVITY

G0 = STANDARD_GRAVITY


@dataclass(frozen=True)
class TrueParameters:
    """The truth a synthetic campaign is made from (physical units)."""

    eps: float = 0.073
    p: float = 0.34
    xi1: float = 0.0013
    xi2: float = 0.006
    k1_n_per_m: float = 1.11e5
    m1_kg: float = 0.61
    phi_d: float = 0.31
    mu: float = 0.35
    weights_g: tuple = (120.0, 85.0, 60.0)
    s_hz_per_m: float = 4.3e6  # detuning sensitivity
    kappa_n_per_v: float = 0.1  # shaker force per drive volt
    kappa_contact: float = math.inf  # tangential contact stiffness kt / k1 (infinite: the rigid slider)

    def __post_init__(self):
        from benchfit.errors import ParameterError
        from benchfit.ranges import KAPPA_CONTACT_RANGE

        lo, hi = KAPPA_CONTACT_RANGE
        if not math.isinf(self.kappa_contact) and not lo <= self.kappa_contact <= hi:
            raise ParameterError(f"kappa_contact must be from {lo:g} to {hi:g} (stiffer is the rigid contact: "
                                 f"infinite), got {self.kappa_contact:g}")

    @property
    def contact(self):
        """None for the paper's rigid contact, else kappa_contact (what the simulator takes)."""
        return None if math.isinf(self.kappa_contact) else float(self.kappa_contact)

    def common_mode(self):
        """Stuck common mode in units of f0: Eq. (3)'s Omega1, or the elastic system's lower mode."""
        from benchfit.model import elastic

        return elastic.stuck_common_mode(self.eps, self.p, self.kappa_contact)

    def mu_n(self, weight_g):
        """Friction force mu N with N the assembly's weight."""
        return self.mu * weight_g * 1e-3 * G0

    def f0_hz(self):
        return float(np.sqrt(self.k1_n_per_m / self.m1_kg) / (2 * np.pi))

    def gain_hz_per_v(self):
        """g = S kappa / k1: Hz of detuning per drive volt, quasi-static."""
        return self.s_hz_per_m * self.kappa_n_per_v / self.k1_n_per_m

    def d_w_hz(self, weight_g):
        """D_w = S phi_d mu N_w / k1: Hz per unit of nondimensional amplitude."""
        return self.s_hz_per_m * self.phi_d * self.mu_n(weight_g) / self.k1_n_per_m

    def q_of_drive(self, drive_v, weight_g):
        """Nondimensional drive q = kappa V / (phi_d mu N) (Eq. 1)."""
        return self.kappa_n_per_v * np.asarray(drive_v, dtype=float) / (self.phi_d * self.mu_n(weight_g))

    def to_dict(self):
        d = asdict(self)
        d["weights_g"] = list(self.weights_g)
        d["kappa_contact"] = None if math.isinf(self.kappa_contact) else self.kappa_contact
        return d


@dataclass(frozen=True)
class Chain:
    """Detector and DSA of the bench."""

    f_r_hz: float = 106.0e6
    loaded_q: float = 3000.0  # bench, room temperature
    k_v_per_rad: float = 1.0
    offset_v: float = 0.002
    rel_noise: float = 0.02
    floor_v: float = 2e-7  # DSA noise floor (rms of the complex line noise)

    def reading_v(self, detuning_hz, rng):
        """Noisy DSA line amplitude (peak volts) of a sinusoidal detuning of the given amplitude: the
        fundamental of K arctan(a sin wt), 2 K tan(arctan(a)/2)."""
        clean = np.abs(2.0 * self.k_v_per_rad * np.tan(phase_error_rad(detuning_hz, self.loaded_q, self.f_r_hz) / 2))
        noisy = clean * (1.0 + self.rel_noise * rng.standard_normal(clean.shape))
        floor = self.floor_v * (rng.standard_normal(clean.shape) + 1j * rng.standard_normal(clean.shape)) / np.sqrt(2)
        return np.abs(noisy + floor)

    def calibration_record(self, offsets_hz, rng, noise_v=5e-5):
        """Detector output against generator offsets (instantaneous volts)."""
        phase = phase_error_rad(offsets_hz, self.loaded_q, self.f_r_hz)
        return self.k_v_per_rad * phase + self.offset_v + noise_v * rng.standard_normal(np.shape(offsets_hz))

    def to_dict(self):
        return asdict(self)
