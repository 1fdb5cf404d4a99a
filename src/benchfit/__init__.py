"""benchfit: bench campaigns for friction dampers in superconducting quarter-wave resonators.

From the raw DSA and phase-detector readings of a bench campaign on a spare cavity, benchfit
calibrates the detuning (Eq. 24), fits the paper's damper model to every damper weight, says what
the data determine, and projects the maximum detuning and forward power of candidate weights::

    import benchfit
    campaign = benchfit.load_campaign("bench_configs/example_106mhz.yaml")
    result = campaign.run()                      # every stage, in memory
    print(result.fit.fit_report())               # lmfit-style, with the determination checks
    print(result.projection[["weight_g", "margin", "max_detuning_hz", "forward_power_w"]])
    result.to_dir("runs/today")                  # what `benchfit run` writes

Subpackages, each named for what it holds:

- :mod:`benchfit.model`        the paper's analytic maximum-response model (Eqs. 1-23)
- :mod:`benchfit.simulate`     exact stick-slip time-domain solver and steady states
- :mod:`benchfit.ingest`       instrument tables and units
- :mod:`benchfit.calibration`  the phase-detector calibration and Eq. 24
- :mod:`benchfit.fits`         damper-off fits, the global damper fit, the determination gate
- :mod:`benchfit.projection`   per-weight results, candidate weights, RF bandwidth and power
- :mod:`benchfit.stages`       the computing stages of a campaign
- :mod:`benchfit.report`       figures and the HTML/Markdown report
- :mod:`benchfit.cli`          the ``benchfit`` command line (thin: parse, call, print)

References
----------
[1] "Damping of vibrations in superconducting quarter wave resonators", TRIUMF ISAC-II: the model
    (Eqs. 1-23), the measurement chain (Eq. 24) and the RF relations (Sec. V). Every "Eq. N" in
    the code is this paper's.
[2] A. Facco, "Mechanical mode damping in superconducting low beta resonators", SRF'97 (1997).
[3] J. P. Den Hartog, "Forced vibrations with combined Coulomb and viscous friction",
    Trans. ASME, Applied Mechanics 53 (1930-31) 107-115.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("benchfit")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0+unknown"

# the API is imported on first use (PEP 562), so that ``benchfit --version`` and the model CLI start fast
_API = {
    "Campaign": "benchfit.campaign", "load_campaign": "benchfit.campaign",
    "CampaignResult": "benchfit.results", "DamperOffResult": "benchfit.fits.damper_off",
    "DamperFit": "benchfit.fits.damper", "FitResult": "benchfit.fitresult", "Parameter": "benchfit.fitresult",
    "BenchfitError": "benchfit.errors", "ConfigError": "benchfit.errors", "InputError": "benchfit.errors",
    "ParameterError": "benchfit.errors", "REFERENCES": "benchfit.references",
}


def __getattr__(name):
    if name in _API:
        import importlib

        value = getattr(importlib.import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'benchfit' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API))


__all__ = [
    "REFERENCES",
    "BenchfitError",
    "Campaign",
    "CampaignResult",
    "ConfigError",
    "DamperFit",
    "DamperOffResult",
    "FitResult",
    "InputError",
    "Parameter",
    "ParameterError",
    "__version__",
    "load_campaign",
]
