"""The project's exceptions.

Every error a user can cause (bad parameters, bad files, bad configuration) is a
:class:`BenchfitError`; the CLI turns it into one line on stderr and exit code 2.
"""


class BenchfitError(Exception):
    """Base class of every error caused by the user's input."""


class ParameterError(BenchfitError, ValueError):
    """A physical or numerical parameter is outside its valid range."""


class InputError(BenchfitError):
    """A data file is malformed: missing column, non-numeric cell, NaN, ..."""


class ConfigError(BenchfitError):
    """A campaign configuration is invalid."""
