"""Reading instrument tables into checked DataFrames in canonical units (V, Hz, s)."""

from benchfit.ingest.readers import KINDS, ExcludeRule, Table, TableSpec, read_table
from benchfit.ingest.units import known_units, to_canonical

__all__ = ["KINDS", "ExcludeRule", "Table", "TableSpec", "known_units", "read_table", "to_canonical"]
