"""Detector calibration and the exact Eq. (24) conversion of readings to detuning."""

from benchfit.calibration.detuning import (
    DetectorCalibration,
    detuning_from_phase_hz,
    detuning_small_angle_hz,
    half_bandwidth_hz,
    phase_error_rad,
    relative_small_angle_error,
)

__all__ = [
    "DetectorCalibration",
    "detuning_from_phase_hz",
    "detuning_small_angle_hz",
    "half_bandwidth_hz",
    "phase_error_rad",
    "relative_small_angle_error",
]
