"""The package's layer order, read from the imports: every import goes to the same or a lower layer, none forms a
cycle between modules (docs/design.md, "Layers"). Imports inside functions count: a lazy import hides a cycle,
it does not remove it."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import lerobot_dough

PACKAGE = Path(lerobot_dough.__file__).parent

#: Low to high. A module may import from its own layer and the layers before it.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("constants",),
    ("utils", "__init__"),
    ("actions",),
    ("sim",),
    ("reward",),
    ("envs",),
    ("dataset",),
    ("policies",),
    ("augment",),
    ("training",),
    ("planning",),
    ("sources",),
    ("robots",),
    ("teleoperators",),
    ("experiment",),
    ("scripts",),
)
LAYER_OF = {name: rank for rank, names in enumerate(LAYERS) for name in names}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def top_part(module: str) -> str:
    """``lerobot_dough.dataset.schema`` -> ``dataset``; the package itself -> ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def imports_of(path: Path, name: str | None = None) -> set[str]:
    """The lerobot_dough modules one file (module ``name``) imports, at module level or inside functions."""
    name = module_name(path) if name is None else name
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            found.add(target)
            # ``from lerobot_dough.x import y`` may name a module y as well as an attribute.
            found.update(f"{target}.{alias.name}" for alias in node.names)
    return {m for m in found if m == "lerobot_dough" or m.startswith("lerobot_dough.")}


def graph() -> dict[str, set[str]]:
    files = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {name: {m for m in imports_of(path) if m in files and m != name} for name, path in files.items()}


def test_every_package_has_a_layer() -> None:
    tops = {top_part(module_name(p)) for p in PACKAGE.rglob("*.py")}
    assert tops - set(LAYER_OF) == set(), "add the new package to LAYERS and to docs/design.md"


def test_imports_only_go_down() -> None:
    upward = [
        f"{src} -> {dst}"
        for src, targets in graph().items()
        for dst in targets
        if LAYER_OF[top_part(dst)] > LAYER_OF[top_part(src)]
    ]
    assert upward == []


def test_no_import_cycles() -> None:
    edges = graph()
    # A package's __init__ re-exporting its own modules is not a cycle of logic: drop the edges from a package
    # to its submodules, keep everything else.
    edges = {src: {d for d in dst if not d.startswith(src + ".")} for src, dst in edges.items()}
    cycles: list[list[str]] = []
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append([*stack[stack.index(nxt) :], nxt])
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node, [])
    assert cycles == []


def test_the_checker_sees_lazy_and_relative_imports(tmp_path: Path) -> None:
    """The reader itself: an import inside a function and a relative import are both found."""
    probe = tmp_path / "probe.py"
    probe.write_text(
        "from . import schema\nfrom .recorder import DoughRecorder\n\n\n"
        "def f():\n    from lerobot_dough.scripts import record\n",
        encoding="utf-8",
    )
    found = imports_of(probe, name="lerobot_dough.dataset.probe")
    assert {
        "lerobot_dough.dataset.schema",
        "lerobot_dough.dataset.recorder",
        "lerobot_dough.scripts",
    } <= found


def test_design_doc_names_every_module() -> None:
    """docs/design.md is the map: its "Modules" section names each module of the package once, and no other."""
    text = (PACKAGE.parent / "docs" / "design.md").read_text(encoding="utf-8")
    section = text.split("\n## Modules\n", 1)[1].split("\n## ", 1)[0]
    named = re.findall(r"`([a-z0-9_/]+\.py)`", section)
    modules = sorted(str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py") if p.name != "__init__.py")
    assert sorted(set(named)) == modules
    assert len(named) == len(set(named)), "a module is named twice"


def test_design_doc_lists_the_layers_in_order() -> None:
    """The layer table of docs/design.md is the order this test enforces."""
    text = (PACKAGE.parent / "docs" / "design.md").read_text(encoding="utf-8")
    section = text.split("\n## Layers\n", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and "`" in line]
    documented = [re.findall(r"`([a-z_]+)/?`", row.split("|")[2])[0] for row in rows]
    assert documented == [name for names in LAYERS for name in names if name != "__init__"]
