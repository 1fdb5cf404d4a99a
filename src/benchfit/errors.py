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
    """A campaign configuration is invalid.

    Attributes
    ----------
    file : str or None
        The configuration file.
    key : str or None
        The key path, dotted (``dampers.sweeps[2].weight_g``).
    line : int or None
        The YAML line of the key, where known.
    """

    def __init__(self, message, *, file=None, key=None, line=None):
        super().__init__(message)
        self.file, self.key, self.line = file, key, line


class ComputationError(Exception):
    """A computation did not reach a result (a simulation that found no orbit, too many events).

    Not a user error: the CLI reports it in one line with exit code 1.
    """
