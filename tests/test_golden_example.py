"""The example campaign's results equal a golden copy, to the bit: restructuring the code (issue 31) must not
change what it computes.

The copy (``tests/golden/example``) holds ``fit.json``, ``projection.csv`` and ``operation.csv`` of the session's
finished example run (the example with the contact comparison, the operation what-if and the RF loop; a fast
report), and ``versions.json``, the numerical libraries it was made with. Bits are compared only under those
versions: another numpy, scipy, numba or lmfit may round differently, and the test then says so and skips. A
change that is meant to change the results refreshes the copy, in the commit that explains why:

    python -m tests.test_golden_example
"""

import difflib
import json
import sys
import tempfile
from pathlib import Path

import pytest

GOLDEN = Path(__file__).resolve().parent / "golden" / "example"
FILES = ("fit.json", "projection.csv", "operation.csv")
LIBRARIES = ("numpy", "scipy", "numba", "lmfit", "pandas")


def _versions():
    from importlib.metadata import version

    return {lib: version(lib) for lib in LIBRARIES} | {"python": f"{sys.version_info[0]}.{sys.version_info[1]}"}


def test_example_outputs_equal_the_golden_copy(finished_example_run):
    made = json.loads((GOLDEN / "versions.json").read_text())
    if made != _versions():
        pytest.skip(f"the golden copy was made with {made}, this is {_versions()}: refresh it to compare bits")
    for name in FILES:
        want = (GOLDEN / name).read_bytes()
        got = (finished_example_run / name).read_bytes()
        if got != want:
            diff = difflib.unified_diff(want.decode().splitlines(), got.decode().splitlines(), "golden", "run",
                                        n=0, lineterm="")
            first = "\n".join(list(diff)[:8])
            raise AssertionError(f"{name} differs from tests/golden/example/{name}:\n{first}")


def refresh():
    """Run the fixture's campaign and store its results as the golden copy."""
    from benchfit.cli import main
    from tests.conftest import _copy_example

    with tempfile.TemporaryDirectory() as tmp:
        cfg = _copy_example(Path(tmp), operation=True, contact=True, loop=True)
        assert main(["run", str(cfg), "--quiet"]) == 0
        run = Path(tmp) / "runs" / "camp" / "run-001"
        GOLDEN.mkdir(parents=True, exist_ok=True)
        for name in FILES:
            (GOLDEN / name).write_bytes((run / name).read_bytes())
    (GOLDEN / "versions.json").write_text(json.dumps(_versions(), indent=1) + "\n")


if __name__ == "__main__":
    refresh()
