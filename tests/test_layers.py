"""The layers of docs/architecture.md hold over every import of src/benchfit, the ones inside functions too.

Two rules, read off the document's list (rank. name: packages): a module imports only packages at its own rank
or below; and no module imports another that imports it back, directly or round a circle (``cli/`` excepted: its
commands are loaded lazily and may name each other). Every ``import`` and ``from ... import`` anywhere in a file
counts, at module level, inside functions, under ``if`` or ``try``; ``from benchfit.a import b`` depends on the
module ``benchfit.a.b`` where there is one, else on ``benchfit.a``.
"""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "benchfit"
DOC = ROOT / "docs" / "architecture.md"


def _name(path: Path):
    return ".".join(path.relative_to(SRC.parent).with_suffix("").parts).removesuffix(".__init__")


MODULES = {_name(p): p for p in SRC.rglob("*.py")}


def _imports(path: Path, mod=None):
    """(line, module) of every benchfit module a file imports (``mod``: its module name, by default from its path),
    wherever the import statement is."""
    mod = mod or _name(path)
    package = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "benchfit":
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                out.append((node.lineno, sub if sub in MODULES else target))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "benchfit"]
    return [(line, m) for line, m in out if m != mod]


def _unit(module):
    """The package (or top-level module) of src/benchfit a module belongs to; "benchfit" for the package itself."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "benchfit"


def _layers():
    """unit -> rank, from the list between the layer markers of docs/architecture.md."""
    text = DOC.read_text()
    block = re.search(r"<!-- layers.*?-->(.*?)<!-- /layers -->", text, re.S)
    assert block, f"{DOC}: no <!-- layers --> list"
    ranks = {}
    for line in block.group(1).splitlines():
        m = re.match(r"\s*(\d+)\.\s*[\w ]+:\s*(.+)$", line)
        if m:
            for unit in m.group(2).split(","):
                ranks[unit.strip()] = int(m.group(1))
    return ranks


def test_every_package_has_its_place_in_the_layers():
    ranks = _layers()
    units = {_unit(m) for m in MODULES}
    assert units - set(ranks) == set(), f"packages missing from {DOC.name}'s layers: {sorted(units - set(ranks))}"
    assert set(ranks) - units == set(), f"{DOC.name} lists what src/benchfit lacks: {sorted(set(ranks) - units)}"


def test_no_import_reaches_up_a_layer():
    ranks = _layers()
    upward = []
    for mod, path in sorted(MODULES.items()):
        for line, dep in _imports(path):
            if dep in MODULES or dep.rsplit(".", 1)[0] in MODULES:
                if ranks[_unit(dep)] > ranks[_unit(mod)]:
                    upward.append(f"{path.relative_to(ROOT)}:{line} imports {dep} "
                                  f"({_unit(mod)} is rank {ranks[_unit(mod)]}, {_unit(dep)} rank {ranks[_unit(dep)]})")
    assert not upward, "imports up a layer:\n" + "\n".join(upward)


def test_no_import_circle_even_inside_functions():
    graph = {m: {d if d in MODULES else d.rsplit(".", 1)[0] for _, d in _imports(p)} & set(MODULES) - {m}
             for m, p in MODULES.items() if _unit(m) != "cli"}
    state = {}

    def visit(m, stack):
        state[m] = "open"
        for d in sorted(graph.get(m, ())):
            if d not in graph:
                continue
            if state.get(d) == "open":
                raise AssertionError("import circle: " + " -> ".join([*stack, m, d]))
            if d not in state:
                visit(d, [*stack, m])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


@pytest.mark.parametrize("source", ["def f():\n    from benchfit.runner import run_stage\n",
                                    "try:\n    import benchfit.cli\nexcept ImportError:\n    pass\n"])
def test_the_reader_sees_imports_inside_functions_and_try(tmp_path, source):
    # the rules are only as good as the reader: an import a function or a try block hides is still seen
    path = tmp_path / "probe.py"
    path.write_text(source)
    assert [m for _, m in _imports(path, "benchfit.fits.probe")] in (["benchfit.runner"], ["benchfit.cli"])
