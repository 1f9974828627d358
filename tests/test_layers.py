"""The layout is in layers, checked from the source: every import of the library, theory, experiments,
benchmarks and examples (those inside functions too) points down or sideways, none closes a circle, and
no experiment imports another (nor does a benchmark import an experiment)."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("rvf_tabular", "theory", "experiments", "benchmarks", "examples")
#: the layers, lowest first: a module may import its own layer and those below
LAYERS = [("rvf_tabular._version", "rvf_tabular.core"), ("rvf_tabular.processes",), ("rvf_tabular.learners",),
          ("rvf_tabular.evaluate", "rvf_tabular.linear"), ("rvf_tabular.toolkit",), ("rvf_tabular.deep",),
          ("rvf_tabular",), ("theory",), ("experiments", "benchmarks", "examples")]


def modules() -> dict[str, Path]:
    """Every module of the checked packages, by dotted name (a package by its own name)."""
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def imports(name: str, path: Path, known: set) -> set[str]:
    """The checked modules ``name`` imports, anywhere in its source (functions included)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:            # a name inside a module: the module
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def layer(name: str) -> int:
    for i, prefixes in enumerate(LAYERS):
        if any(name == p or name.startswith(p + ".") for p in prefixes if p != "rvf_tabular"):
            return i
    return LAYERS.index(("rvf_tabular",)) if name == "rvf_tabular" else -1


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {m: imports(m, p, set(mods)) for m, p in mods.items()}


def test_every_module_is_in_a_layer():
    assert [m for m in graph() if layer(m) < 0] == []


def test_no_import_points_up():
    upward = [(m, t) for m, ts in graph().items() for t in ts if layer(t) > layer(m)]
    assert upward == [], upward


def test_no_import_closes_a_circle():
    g, state, cycles = graph(), {}, []

    def visit(m, stack):
        state[m] = "open"
        for t in sorted(g[m]):
            if state.get(t) == "open":
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t, stack + [t])
        state[m] = "done"
    for m in sorted(g):
        if m not in state:
            visit(m, [m])
    assert cycles == [], cycles


def test_no_experiment_imports_another_and_benchmarks_import_no_experiment():
    bad = [(m, t) for m, ts in graph().items() for t in ts
           if t.startswith("experiments") and (m.startswith("experiments.") or m.startswith("benchmarks")
                                               or m.startswith("theory") or m.startswith("rvf_tabular"))]
    assert bad == [], bad


def test_the_checker_sees_imports_inside_functions(tmp_path):
    """A planted upward import inside a function is found (the check reads the whole source)."""
    path = tmp_path / "x.py"
    path.write_text("def f():\n    from ..toolkit import cli\n")
    known = {"rvf_tabular.core.x", "rvf_tabular.toolkit.cli", "rvf_tabular.toolkit"}
    assert imports("rvf_tabular.core.x", path, known) == {"rvf_tabular.toolkit.cli"}
    assert layer("rvf_tabular.toolkit.cli") > layer("rvf_tabular.core.x")
