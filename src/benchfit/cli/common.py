"""Small helpers shared by the subcommands: number parsing and JSON output."""

import argparse
import json
import math


def finite_float(text):
    """argparse type: a finite float (NaN and inf are rejected with a clear message)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def bounded_float(low, high, *, low_inclusive=True):
    """argparse type: a finite float in [low, high] (or (low, high]); out of range says the range expected."""

    def parse(text):
        value = finite_float(text)
        below = value < low if low_inclusive else value <= low
        if below or value > high:
            lo = f"{low:g}" + ("" if low_inclusive else " (exclusive)")
            raise argparse.ArgumentTypeError(f"expected a number from {lo} to {high:g}, got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


def bounded_int(low, high):
    """argparse type: an integer in [low, high]."""

    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected an integer from {low} to {high}, got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


#: a nondimensional drive q = F / (phi_d mu N): beyond 1e6 every response is far past any bench or cavity
DRIVE_Q = bounded_float(0.0, 1.0e6)


def add_damper_arguments(parser):
    """The nondimensional parameter set of Eq. (2)."""
    g = parser.add_argument_group("damper parameters (Eq. 1)")
    g.add_argument("--eps", type=bounded_float(0.0, 1.0e3, low_inclusive=False), required=True,
                   help="mass ratio m2/m1")
    g.add_argument("--p", type=bounded_float(0.0, 1.0e4, low_inclusive=False), required=True,
                   help="stiffness ratio k2/k1")
    g.add_argument("--xi1", type=finite_float, required=True, help="inner-conductor damping ratio")
    g.add_argument("--xi2", type=finite_float, required=True, help="reinforcing-tube damping ratio")
    g.add_argument("--dim", type=int, choices=(1, 2), default=1, help="1D drive or 2D circular drive")


def print_json(obj):
    print(json.dumps(obj, indent=2, allow_nan=False))
