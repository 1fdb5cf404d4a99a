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


def add_damper_arguments(parser):
    """The nondimensional parameter set of Eq. (2)."""
    g = parser.add_argument_group("damper parameters (Eq. 1)")
    g.add_argument("--eps", type=finite_float, required=True, help="mass ratio m2/m1")
    g.add_argument("--p", type=finite_float, required=True, help="stiffness ratio k2/k1")
    g.add_argument("--xi1", type=finite_float, required=True, help="inner-conductor damping ratio")
    g.add_argument("--xi2", type=finite_float, required=True, help="reinforcing-tube damping ratio")
    g.add_argument("--dim", type=int, choices=(1, 2), default=1, help="1D drive or 2D circular drive")


def print_json(obj):
    print(json.dumps(obj, indent=2, allow_nan=False))
