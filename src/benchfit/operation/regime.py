"""The installed damper's regime under each record's measured excitation, as the operation what-if simulated it.

The microphonics stage places a record on the bench curve from its peak detuning alone (it runs before the what-if);
where the what-if ran, its Monte Carlo of the installed damper at scale 1 is the better witness: the report and the
run log read it from here.
"""


def whatif_regimes(op):
    """Per record, the installed damper's regime under the measured excitation as the what-if simulated it (scale
    1, the highest dimension computed): "stick", or how much of the time it slips. ``op``: an
    :class:`~benchfit.operation.result.OperationResult`, or None (then empty)."""
    if op is None or not op.row_records:
        return {}
    installed = op.installed_weight_g
    out = {}
    for name in {r["record"] for r in op.row_records}:
        mine = [r for r in op.row_records if r["record"] == name and r["weight_g"] == installed and r["scale"] == 1.0]
        if not mine:
            continue
        r = max(mine, key=lambda r: r.get("dim", 1))
        out[name] = ("stick (what-if, {d}D)" if r["slip_fraction"] == 0 else
                     "slips {p:.2g} % of the time (what-if, {d}D)").format(d=r.get("dim", 1),
                                                                           p=100 * r["slip_fraction"])
    return out
