"""Online microphonics records: Eq. 24 conversion, histogram, spectrum, bench-curve placement."""

from benchfit.microphonics.analysis import (
    RecordAnalysis,
    analyse_record,
    gaussian_fit,
    lightest_safe_weight,
    place_on_bench_curve,
    record_detuning,
    spectrum_peaks,
)

__all__ = ["RecordAnalysis", "analyse_record", "gaussian_fit", "lightest_safe_weight", "place_on_bench_curve",
           "record_detuning", "spectrum_peaks"]
