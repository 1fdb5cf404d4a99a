"""A campaign from a notebook: load it, run it, look at the results (``benchfit run`` is this, plus files).

>>> import benchfit
>>> campaign = benchfit.load_campaign("bench_configs/example_106mhz.yaml")   # doctest: +SKIP
>>> result = campaign.run()                   # computes every stage, writes nothing  # doctest: +SKIP
>>> print(result.fit.fit_report())                                                    # doctest: +SKIP
>>> result.projection[["weight_g", "margin", "max_detuning_hz", "forward_power_w"]]   # doctest: +SKIP
"""

from dataclasses import dataclass
from pathlib import Path

from benchfit.config import CampaignConfig, load_config
from benchfit.results import CampaignResult
from benchfit.stages import analysis, steps


@dataclass
class Campaign:
    """A validated campaign configuration and its checked data; nothing computed yet.

    Attributes
    ----------
    config : CampaignConfig
        The validated settings, with every data file resolved.
    tables : dict
        Name -> :class:`benchfit.ingest.Table`: every data file read and checked, in canonical units.
    """

    config: CampaignConfig
    tables: dict

    @property
    def name(self):
        return self.config.name

    def run(self, out_dir=None, *, workers=None, force=False, quiet=True):
        """Compute every stage; write nothing unless ``out_dir`` is given.

        Parameters
        ----------
        out_dir : str or Path, optional
            When given, also write a run directory there, exactly as ``benchfit run --out out_dir``
            does (``out_dir/<config stem>/run-NNN/``; an unchanged campaign reuses its last run).
        workers : int, optional
            Processes for the exact simulations (default: all CPUs).
        force : bool
            With ``out_dir``: recompute every stage into a new run directory.
        quiet : bool
            With ``out_dir``: no progress lines on stderr.

        Returns
        -------
        CampaignResult
            ``.calibration``, ``.damper_off``, ``.fit``, ``.projection`` (a DataFrame), ``.microphonics``,
            ``.operation``, ``.fit_json``; ``.run_dir`` when written. ``.determined`` says whether the data
            determine the fit.

        Raises
        ------
        InputError, ConfigError
            Data that cannot be calibrated or fitted, a runs folder that cannot be made.
        """
        if out_dir is not None:
            from benchfit.runner import run_loaded

            return run_loaded(self, out_dir=out_dir, force=force, quiet=quiet, workers=workers).result
        res = CampaignResult(config=self.config, tables=self.tables, workers=workers)
        steps.compute_analysis(res)
        steps.compute_projection(res)
        steps.compute_microphonics(res)
        steps.compute_operation(res)
        return res


def load_campaign(path) -> Campaign:
    """Read and validate a campaign YAML and every data file it names; compute nothing.

    Parameters
    ----------
    path : str or Path
        The campaign's YAML file (data paths in it are relative to it).

    Returns
    -------
    Campaign

    Raises
    ------
    ConfigError
        The configuration is invalid (the message names the file, the key and the line).
    InputError
        A data file is malformed (the message names the file and the line).
    """
    cfg = load_config(Path(path))
    return Campaign(config=cfg, tables=analysis.ingest(cfg))
