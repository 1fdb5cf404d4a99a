"""The operation what-if's result as data: :class:`OperationResult`, what :func:`benchfit.operation.whatif.operate`
returns and ``operation.json`` (with ``operation_loop.json``, the RF loop's part) serialises.

Each field is one part of the document; the report, the run log and ``benchfit operate`` read them as attributes.
The entries inside (a record's excitation, a row, a closure check, a decision) stay plain JSON-ready dicts, keyed as
the files are, so that the JSON and the CSV are these objects written out unchanged.
"""

from dataclasses import dataclass

import pandas as pd


@dataclass
class OperationResult:
    """Every candidate damper under the excitation of every online record (see :mod:`benchfit.operation.whatif`)."""

    #: per record: the mode fitted to its spectrum, its checks, the tip force inferred, whether it is reliable
    excitation: list
    #: one dict per (record, weight, scale, dim): the columns of ``operation.csv`` (:attr:`rows` as a DataFrame)
    row_records: list
    #: per record and dimension: the installed damper's predicted rms range against the measured rms
    closure: list
    #: per record and weight (2D: "<w> (2D)"): the excitation scales found (slip onset, lost control, excursions)
    margins: dict
    #: per (record, weight, dim): the detuning histogram under the measured excitation
    histograms: list
    #: per record: the measured detuning's histogram on the same bins
    measured_histograms: dict
    installed_weight_g: float
    dims: list
    #: per margin: the one weight common to every cavity (the worst record decides), with the forward power
    decision_common: dict
    #: per margin: each cavity's own lightest-power weight that meets the limit there
    decision_per_record: dict
    #: the stated precision (``operation.precision``), or the fixed count that replaced it
    precision: dict
    fixed_realisations: int | None
    max_realisations: int
    max_excursions_per_hour: float
    contact: str
    kappa_contact: float | None
    #: what the Monte Carlo assumed, in words
    assumptions: str
    #: the RF loop under each candidate (``operation_loop.json``), when the campaign has an rf section
    loop: dict | None = None

    @property
    def rows(self):
        """The predictions as a DataFrame with the columns of ``operation.csv``."""
        return pd.DataFrame(self.row_records)

    @property
    def recommendation(self):
        """The common decision (``decision_common``), under the key the report and earlier runs use."""
        return self.decision_common

    def to_dict(self):
        """``operation.json``'s document, with ``loop`` (``operation_loop.json``'s) first when there is one."""
        head = {"loop": self.loop} if self.loop is not None else {}
        return {**head, "excitation": self.excitation, "rows": self.row_records, "closure": self.closure,
                "histograms": self.histograms, "margins": self.margins,
                "measured_histograms": self.measured_histograms, "installed_weight_g": self.installed_weight_g,
                "dims": self.dims, "recommendation": self.decision_common, "precision": self.precision,
                "fixed_realisations": self.fixed_realisations, "max_realisations": self.max_realisations,
                "max_excursions_per_hour": self.max_excursions_per_hour, "decision_common": self.decision_common,
                "decision_per_record": self.decision_per_record, "contact": self.contact,
                "kappa_contact": self.kappa_contact, "assumptions": self.assumptions}

    @classmethod
    def from_dict(cls, d, loop=None):
        """From ``operation.json``'s document (and ``operation_loop.json``'s, when written apart)."""
        return cls(excitation=d["excitation"], row_records=d["rows"], closure=d["closure"], margins=d["margins"],
                   histograms=d["histograms"], measured_histograms=d["measured_histograms"],
                   installed_weight_g=d["installed_weight_g"], dims=d["dims"],
                   decision_common=d.get("decision_common", d["recommendation"]),
                   decision_per_record=d["decision_per_record"], precision=d["precision"],
                   fixed_realisations=d["fixed_realisations"], max_realisations=d["max_realisations"],
                   max_excursions_per_hour=d["max_excursions_per_hour"], contact=d["contact"],
                   kappa_contact=d["kappa_contact"], assumptions=d["assumptions"],
                   loop=loop if loop is not None else d.get("loop"))
