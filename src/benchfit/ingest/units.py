"""Units of instrument columns, converted once at the edge to benchfit's canonical units.

Canonical units: volts (amplitude of a line as a *peak* value, or an instantaneous
voltage), hertz, seconds. Amplitude units:

- ``V``/``Vpk``, ``mV``/``mVpk``: peak volts;
- ``Vrms``, ``mVrms``: rms of a sinusoid, times sqrt(2) to peak;
- ``dBV``, ``dBVrms``: dB re 1 V rms (the usual dBV convention), to peak;
- ``dBVpk``: dB re 1 V peak.

Instantaneous voltages (a detector output against generator offset, a phase-error time
record) use ``V`` or ``mV``; rms and dB units are rejected there, since they describe a
line's amplitude, not a sample.
"""

import numpy as np

from benchfit.errors import InputError

SQRT2 = float(np.sqrt(2.0))

_VOLTAGE = {
    "V": lambda x: x,
    "Vpk": lambda x: x,
    "mV": lambda x: x * 1e-3,
    "mVpk": lambda x: x * 1e-3,
    "Vrms": lambda x: x * SQRT2,
    "mVrms": lambda x: x * 1e-3 * SQRT2,
    "dBV": lambda x: 10.0 ** (x / 20.0) * SQRT2,
    "dBVrms": lambda x: 10.0 ** (x / 20.0) * SQRT2,
    "dBVpk": lambda x: 10.0 ** (x / 20.0),
}
_FREQUENCY = {"Hz": lambda x: x, "mHz": lambda x: x * 1e-3, "kHz": lambda x: x * 1e3}
_TIME = {"s": lambda x: x, "ms": lambda x: x * 1e-3, "us": lambda x: x * 1e-6}

#: quantity -> {unit name: converter to the canonical unit}
UNITS = {
    "amplitude": _VOLTAGE,
    "voltage": {k: _VOLTAGE[k] for k in ("V", "mV")},
    "frequency": _FREQUENCY,
    "time": _TIME,
}
CANONICAL = {"amplitude": "V", "voltage": "V", "frequency": "Hz", "time": "s"}


def known_units(quantity):
    return sorted(UNITS[quantity])


def check_unit(quantity, unit, where):
    """Raise InputError naming ``where`` when ``unit`` is not a unit of ``quantity``."""
    if unit not in UNITS[quantity]:
        raise InputError(
            f"{where}: unknown unit {unit!r} for a {quantity} column; expected one of "
            f"{', '.join(known_units(quantity))}"
        )


def to_canonical(values, quantity, unit, where="column"):
    """Convert an array from ``unit`` to the canonical unit of ``quantity``."""
    check_unit(quantity, unit, where)
    return UNITS[quantity][unit](np.asarray(values, dtype=float))
