"""Projection of a fitted damper to candidate weights, and the RF bandwidth and power it implies."""

from benchfit.projection.weights import (
    PROJECTION_COLUMNS,
    Cavity,
    Constants,
    Measured,
    fit_json,
    project,
    sample_fit,
    weight_results,
)

__all__ = ["PROJECTION_COLUMNS", "Cavity", "Constants", "Measured", "fit_json", "project", "sample_fit",
           "weight_results"]
