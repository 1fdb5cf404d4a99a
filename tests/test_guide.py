"""The user guide's code blocks run, in order, as written (docs/guide.md cannot go stale)."""

import os
import re
from pathlib import Path

import matplotlib
import pytest

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "guide.md"


@pytest.mark.long
@pytest.mark.xdist_group("example")
def test_guide_code_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", GUIDE.read_text(), flags=re.S)
    assert len(blocks) >= 6
    matplotlib.use("Agg")
    namespace = {}
    cwd = os.getcwd()
    environ = dict(os.environ)
    os.chdir(ROOT)  # the guide runs from the repository's top folder
    try:
        for k, code in enumerate(blocks):
            exec(compile(code, f"{GUIDE.name}[block {k}]", "exec"), namespace)  # noqa: S102
    finally:
        os.chdir(cwd)
        os.environ.clear()
        os.environ.update(environ)  # the control-room section sets the loopback Channel Access environment
    out = capsys.readouterr().out
    assert "[[Determination]]" in out and "determined by the data = yes" in out
    assert "forward_power_w" in out and "report.html" in out
    # from the control room: the soft IOC served, both records acquired whole, the microphonics table of them
    assert "serving 16 PVs on 127.0.0.1:" in out
    assert "DEMO:cav1:PHASE_ERR ['DEMO_cav1_PHASE_ERR.h5'] gaps: 0 complete: True" in out
    assert "DEMO_cav4_PHASE_ERR" in out and "mean rms over 2 records" in out


def test_guide_names_the_paper_and_cite_prints_it(capsys):
    from benchfit.cli import main

    text = GUIDE.read_text()
    assert "Damping of vibrations in superconducting quarter wave resonators" in text and "Den Hartog" in text
    try:
        main(["--cite"])
    except SystemExit as exc:
        assert exc.code == 0
    out = capsys.readouterr().out
    assert "Damping of vibrations in superconducting quarter wave resonators" in out and "Den Hartog" in out
    import benchfit

    assert "Damping of vibrations in superconducting quarter wave resonators" in benchfit.__doc__
