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
