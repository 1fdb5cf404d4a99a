"""Figures as jobs, rendered concurrently: drawing and PNG encoding are most of a report's time.

A :class:`FigureJob` says what to draw (a function of a fresh matplotlib figure) and where to
save it. :func:`render` runs the jobs in worker processes forked from this one (they inherit the
data the drawing functions close over, so nothing is pickled but the job's index and the path
back), or in this process when there is one job, one CPU, or no ``fork`` on the platform. Files
are written atomically (``.part`` then rename), so a killed report leaves no half figure.

What a figure costs is mostly matplotlib's axes machinery, not pixels: a layout engine (constrained, tight)
draws every figure twice, and each tick is a handful of artists. So the figures have fixed margins in
inches (:func:`fixed_margins`, set per job), and log axes have plain-text labels and minor ticks at 2 and
5 of each decade only (:func:`light_log_axes`, not mathtext and the eight of matplotlib's default).
"""

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, LogFormatterSciNotation, LogLocator

from benchfit.pools import process_pool

DPI = 110


@dataclass
class FigureJob:
    key: str  # the report's name for it
    name: str  # file stem under figures/
    draw: object  # draw(fig) -> None
    size: tuple = (7.0, 4.5)
    layout: str | None = None  # a matplotlib layout engine ("constrained"): twice the cost of fixed margins
    formats: tuple = ("png",)
    extra: dict = field(default_factory=dict)
    margins: dict = field(default_factory=dict)  # fixed_margins() keywords when there is no layout engine
    returns_data: bool = False  # draw(fig) returns what it computed, for render(..., with_data=True)


def new_figure(size=(7.0, 4.5), layout=None):
    fig = Figure(figsize=size, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def fixed_margins(fig, left=0.8, right=0.2, bottom=0.55, top=0.4, wspace=0.3, hspace=0.5):
    """Subplot margins in inches (room for tick labels, an axis label and a title at the report's font sizes),
    so that a figure keeps its margins whatever its size; ``wspace`` and ``hspace`` as in ``subplots_adjust``."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h, wspace=wspace,
                        hspace=hspace)


#: log axes spanning more decades than this get the light minor ticks (over fewer, matplotlib labels its minor
#: ticks, and they are the axis's only labels)
LIGHT_MINOR_DECADES = 2.0
_SUPERSCRIPT = str.maketrans("0123456789-", "\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079\u207b")
_MATHDEFAULT = re.compile(r"^\$\\mathdefault\{(.*)\}\$$")
_POWER = re.compile(r"\^\{(-?\d+)\}")


class PlainLogFormatter(LogFormatterSciNotation):
    """matplotlib's log labels (10^-4, 2 x 10^0) in plain text with Unicode superscripts: the same labels, without
    parsing mathtext for each (a tenth of a figure's cost in a fresh worker)."""

    def __init__(self, *args, plain=False, **kw):
        super().__init__(*args, **kw)
        self.plain = plain  # decimals ("2", "0.5") instead of powers ("2×10⁰"), on the ticks matplotlib labels

    def __call__(self, x, pos=None):
        label = super().__call__(x, pos)
        if self.plain and label:
            return f"{x:g}"
        m = _MATHDEFAULT.match(label)
        if m is None:
            return label
        return _POWER.sub(lambda g: g.group(1).translate(_SUPERSCRIPT), m.group(1).replace("\\times", "\u00d7"))


def light_log_axes(fig):
    """Log axes: labels in plain text (:class:`PlainLogFormatter`), and over several decades minor ticks at 2 and 5
    of each decade only (matplotlib's default puts eight, each a tick object with its lines and labels, which is
    most of a log-log figure's cost)."""
    for ax in fig.axes:
        for axis, lim in ((ax.xaxis, ax.get_xlim), (ax.yaxis, ax.get_ylim)):
            if axis.get_scale() != "log" or isinstance(axis.get_major_locator(), FixedLocator):
                continue  # not a log axis, or one whose drawing chose its ticks' labels
            lo, hi = sorted(lim())
            decades = math.log10(hi / lo) if lo > 0 else math.inf
            # an axis within two decades of ordinary numbers reads better in decimals (matplotlib labels its minor
            # ticks there: 2×10⁰, 3×10⁰ otherwise)
            plain = lo >= 1e-3 and hi <= 1e4 and decades <= 2.0
            axis.set_major_formatter(PlainLogFormatter(10.0, plain=plain))
            axis.set_minor_formatter(PlainLogFormatter(10.0, labelOnlyBase=False, plain=plain))
            if decades > LIGHT_MINOR_DECADES and math.isfinite(decades):
                axis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))


def save_figure(fig, d: Path, name, formats=("png",)):
    """The figure as figures/<name>.png (and .svg when asked), written atomically; returns the PNG path."""
    out = Path(d) / "figures"
    out.mkdir(exist_ok=True)
    png = out / f"{name}.png"
    fig.savefig(png.with_suffix(".png.part"), format="png", dpi=DPI)
    png.with_suffix(".png.part").replace(png)
    if "svg" in formats:
        svg = out / f"{name}.svg"
        fig.savefig(svg.with_suffix(".svg.part"), format="svg")
        svg.with_suffix(".svg.part").replace(svg)
    return png


#: titles at a fixed height above their axes: matplotlib otherwise measures every axes' tick labels at each draw
#: to lift the title clear of any at the top (6-11 % of the report; no figure here has ticks at the top)
_STYLE = {"axes.titley": 1.0}


def _run(job: FigureJob, d):
    """Draw and save one job: (png path, what its draw function returned)."""
    import matplotlib

    with matplotlib.rc_context(_STYLE):
        fig = new_figure(job.size, job.layout)
        if job.layout is None:
            fixed_margins(fig, **job.margins)  # before drawing: a draw function may set its own
        data = job.draw(fig)
        data = data if job.returns_data else None  # a drawing function may return its axes, which stay here
        light_log_axes(fig)
        return save_figure(fig, d, job.name, job.formats), data


_JOBS: list = []  # set before forking: the workers read their job from here
_DIR = None


def _worker(i):
    png, data = _run(_JOBS[i], _DIR)
    return str(png), data


def _workers():
    from benchfit.cpus import available_cpus

    return min(available_cpus(), 4)


def render(jobs, d: Path, workers=None, with_data=False):
    """Render every job into ``d/figures``; returns {key: png path}, in the jobs' order.

    ``with_data``: also return {key: what the draw function returned} of the jobs with ``returns_data`` (the
    figure's own computation, such as a simulation it plots, done in the worker; it must pickle), as
    ``(paths, data)``."""
    global _JOBS, _DIR
    import multiprocessing as mp

    workers = _workers() if workers is None else workers
    if workers <= 1 or len(jobs) <= 1 or "fork" not in mp.get_all_start_methods():
        done = {j.key: _run(j, d) for j in jobs}
    else:
        (Path(d) / "figures").mkdir(exist_ok=True)
        _JOBS, _DIR = list(jobs), Path(d)
        # the slowest first, so that the pool's last job is a short one
        order = sorted(range(len(jobs)), key=lambda i: -jobs[i].extra.get("cost", 1.0))
        try:
            with process_pool(min(workers, len(jobs)), mp_context=mp.get_context("fork")) as pool:
                out = dict(zip(order, pool.map(_worker, order), strict=True))
        except BaseException:  # the pool stopped its workers, maybe mid-write: no partial figure stays
            for part in (Path(d) / "figures").glob("*.part"):
                part.unlink(missing_ok=True)
            raise
        finally:
            _JOBS, _DIR = [], None
        done = {jobs[i].key: (Path(out[i][0]), out[i][1]) for i in range(len(jobs))}
    paths = {k: png for k, (png, _) in done.items()}
    if with_data:
        return paths, {k: data for k, (_, data) in done.items() if data is not None}
    return paths
