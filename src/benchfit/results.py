"""Result objects of a campaign: plain data, with the run directory and the report as views of them.

:class:`CampaignResult` is what :meth:`benchfit.Campaign.run` returns and what ``benchfit run``
writes: the runner fills one stage by stage, and its files are serialisations of these fields.
"""

import html
import math
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from benchfit.fits.damper_off import DamperOffResult
from benchfit.operation.result import OperationResult


@dataclass
class CampaignResult:
    """Everything a campaign computes, stage by stage (a field is None until its stage has run).

    Attributes
    ----------
    config : benchfit.config.CampaignConfig
        The validated configuration.
    tables : dict
        Name -> :class:`benchfit.ingest.Table`, the checked data in canonical units.
    calibration : benchfit.calibration.DetectorCalibration
        The phase-detector calibration (Eq. 24).
    converted : dict
        Name -> DataFrame of every bench table with ``detuning_hz`` added.
    damper_off : DamperOffResult
    fit : benchfit.fits.DamperFit
        The global damper fit, with its determination gate (``fit.determined``).
    constants : benchfit.projection.Constants
    fit_json : dict
        The ``fit.json`` document (per-weight mu N, plateau, thresholds with errors).
    projection_rows : list of dict
        One row per candidate weight and margin (``projection.csv``).
    microphonics : dict or None
        The online records' analysis, when the campaign has records.
    run_dir : pathlib.Path or None
        Where ``benchfit run`` wrote it, if it did.
    """

    config: object
    tables: dict
    workers: int | None = None
    calibration: object = None
    converted: dict | None = None
    damper_off: DamperOffResult | None = None
    fit: object = None
    constants: object = None
    fit_json: dict | None = None
    projection_rows: list | None = None
    microphonics: dict | None = None
    operation: OperationResult | None = None  # the what-if (operation.json; its loop operation_loop.json)
    run_dir: Path | None = None
    stages: dict = field(default_factory=dict)
    #: record name -> RecordAnalysis computed elsewhere (a batch workflow's per-record stage)
    analysed_records: dict = field(default_factory=dict)
    quiet: bool = True

    # -- views ----------------------------------------------------------------------------------------
    @property
    def projection(self):
        """The projection as a DataFrame with the columns of ``projection.csv``."""
        from benchfit.projection import PROJECTION_COLUMNS

        if self.projection_rows is None:
            return None
        rows = self.projection_rows
        cols = [c for c in PROJECTION_COLUMNS if rows and c in rows[0]]
        return pd.DataFrame(rows)[cols] if rows else pd.DataFrame(columns=PROJECTION_COLUMNS)

    @property
    def operation_loop(self):
        """The RF loop under each candidate (``operation_loop.csv``: one row per record, weight, dim and loaded Q) as
        a DataFrame, or None when the campaign has no ``rf`` section."""
        loop = self.operation.loop if self.operation is not None else None
        if loop is None:
            return None
        from benchfit.operation.loop import LOOP_COLUMNS

        return pd.DataFrame(loop["rows"]).reindex(columns=list(LOOP_COLUMNS))

    @property
    def determined(self):
        """True when the global fit converged and its data determine it (the determination gate)."""
        return bool(self.fit_json and self.fit_json.get("converged"))

    def to_dir(self, path):
        """Write every artifact ``benchfit run`` writes into the new directory ``path``; return it.

        Raises
        ------
        ConfigError
            ``path`` exists already (nothing is overwritten).
        """
        from benchfit.artifacts import write_result

        return write_result(self, Path(path))

    def report(self, path):
        """Write the report (report.html, report.md, figures/) into the directory ``path``; return it."""
        from benchfit.artifacts import write_report

        return write_report(self, Path(path))

    def summary_rows(self):
        """(label, text) pairs: the decision-relevant numbers, for ``__str__`` and notebooks."""
        rows = [("campaign", self.config.name)]
        if self.fit_json is not None:
            rows.append(("fit", "converged and determined by the data" if self.determined else
                         "NOT determined by the data: " + "; ".join(
                             (self.fit_json.get("determination") or {}).get("not_determined", [])[:2])))
            for w in self.fit_json["weights"]:
                rows.append((f"{w['weight_g']:g} g", f"mu N = {_pm(w['mu_n'])} N, plateau {_pm(w['plateau_hz'])} Hz"))
        if self.projection_rows:
            for r in self.projection_rows:
                rows.append((f"project {r['weight_g']:g} g, margin {r['margin']:g}",
                             f"max detuning {r['max_detuning_hz']:.3g} Hz "
                             f"({r['max_detuning_hz_lo']:.3g}..{r['max_detuning_hz_hi']:.3g}), "
                             f"forward power {r['forward_power_w']:.4g} W"))
        return rows

    def __str__(self):
        rows = self.summary_rows()
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)

    def _repr_html_(self):
        body = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
                       for k, v in self.summary_rows())
        return f"<table>{body}</table>"


def _pm(p):
    v, s = p.get("value"), p.get("stderr")
    if v is None:
        return "not determined"
    if s is None or not math.isfinite(s):
        return f"{v:.4g}"
    return f"{v:.4g} ± {s:.2g}"
