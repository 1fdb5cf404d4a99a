"""benchfit: bench campaigns for friction dampers in superconducting quarter-wave resonators.

Subpackages, each named for what it holds:

- :mod:`benchfit.model`     the paper's analytic maximum-response model (Eqs. 1-23)
- :mod:`benchfit.simulate`  exact stick-slip time-domain solver and steady states
- :mod:`benchfit.cli`       the ``benchfit`` command line (thin: parse, call, print)
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("benchfit")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0+unknown"

__all__ = ["__version__"]
