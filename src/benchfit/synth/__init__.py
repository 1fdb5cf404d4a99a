"""Synthetic bench campaigns: the simulator plus the documented measurement chain."""

from benchfit.synth.chain import Chain, TrueParameters

__all__ = ["Chain", "TrueParameters"]
