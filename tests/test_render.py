"""Figures rendered concurrently are the figures rendered one by one; a failing figure fails the report."""

import pytest

from benchfit.report.render import FigureJob, render


def _jobs():
    def line(k):
        def draw(fig):
            ax = fig.add_subplot()
            ax.plot([0, 1, 2], [0, k, k * k], "o-")
            ax.set_title(f"figure {k}")

        return draw

    return [FigureJob(f"f{k}", f"figure_{k}", line(k), (3.0, 2.0), extra={"cost": k}) for k in range(4)]


def test_concurrent_equals_serial(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    serial = render(_jobs(), a, workers=1)
    parallel = render(_jobs(), b, workers=2)
    assert list(serial) == list(parallel) == ["f0", "f1", "f2", "f3"]  # the jobs' order, whatever ran first
    for k in serial:
        assert serial[k].read_bytes() == parallel[k].read_bytes()
        assert parallel[k].parent == b / "figures"


def test_a_failing_figure_raises_and_leaves_no_partial_file(tmp_path):
    def broken(fig):
        raise ValueError("no data to draw")

    jobs = _jobs() + [FigureJob("bad", "bad", broken)]
    with pytest.raises(ValueError, match="no data to draw"):
        render(jobs, tmp_path, workers=2)
    assert not list((tmp_path / "figures").glob("*.part")) and not (tmp_path / "figures" / "bad.png").exists()


def test_a_figure_returns_what_it_computed_serial_and_concurrent(tmp_path):
    def simulate(fig):
        ax = fig.add_subplot()
        ax.loglog([1e-3, 1.0], [1.0, 1e3])
        return {"peak": 1e3}

    jobs = _jobs() + [FigureJob("sim", "sim", simulate, returns_data=True)]
    for workers in (1, 2):
        d = tmp_path / f"w{workers}"
        d.mkdir()
        figs, data = render(jobs, d, workers=workers, with_data=True)
        assert list(figs) == ["f0", "f1", "f2", "f3", "sim"]
        assert data == {"sim": {"peak": 1e3}}  # the jobs without returns_data return nothing (not their axes)


def test_log_axes_get_plain_labels_and_light_minor_ticks():
    from benchfit.report.render import light_log_axes, new_figure

    fig = new_figure()
    wide, narrow = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    wide.loglog([1e-4, 1e2], [1e-4, 1e2])
    narrow.semilogy([0, 1], [1.0, 4.0])
    light_log_axes(fig)
    fig.canvas.draw()
    labels = [t.get_text() for t in wide.get_xticklabels() if t.get_text()]
    assert "10\u207b\u00b2" in labels and not any("$" in t for t in labels)  # 10^-2, no mathtext
    assert list(wide.xaxis.get_minor_locator()._subs) == [2.0, 5.0]  # six decades: 2 and 5 only
    assert list(narrow.yaxis.get_minor_locator()._subs) != [2.0, 5.0]  # under a decade: matplotlib's own minors
    # within two decades of ordinary numbers, decimals where matplotlib puts 2×10⁰
    minor = [t.get_text() for t in narrow.yaxis.get_minorticklabels() if t.get_text()]
    assert "2" in minor and "3" in minor and not any("\u00d7" in t for t in minor), minor


def test_a_log_axis_whose_ticks_the_drawing_fixed_keeps_its_labels():
    """The operation scan labels the excitation scales it simulated (1, 2, 5): light_log_axes leaves such an
    axis alone (its own log labels would drop the 5)."""
    from benchfit.report import figures
    from benchfit.report.render import light_log_axes, new_figure

    rows = [{"record": "r", "weight_g": 60.0, "dim": 1, "scale": s, "rms_hz": s, "slip_fraction": 0.1 * s}
            for s in (1.0, 2.0, 5.0)]
    fig = new_figure()
    ax_rms, ax_slip = figures.operation_scan(fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2), rows, "r")
    light_log_axes(fig)
    fig.canvas.draw()
    for ax in (ax_rms, ax_slip):
        assert [t.get_text() for t in ax.get_xticklabels()] == ["1", "2", "5"]
        assert not ax.xaxis.get_minorticklabels()
