"""The package's layers import downwards only, and no module imports another module's private names.

Layers, bottom to top (README "Layers"): geometry, schema, batch, io, processes, checks -> scene -> sources, render ->
data -> models, metrics -> tasks, viz -> zoo -> cli. A module may import its own layer or lower ones. Inside
``data``, ``sources.synthetic`` and ``sources.argoverse2`` the modules have an order too (README, below the
picture): `INNER_ORDER`.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "scgan_zoo"
LAYERS = [
    {"geometry", "schema", "batch", "io", "processes", "checks"},
    {"scene"},
    {"sources", "render"},
    {"data"},
    {"models", "metrics"},
    {"tasks", "viz"},
    {"zoo"},
    {"cli", "__main__", "__init__"},
]
LEVEL = {name: i for i, names in enumerate(LAYERS) for name in names}
INNER_ORDER: dict[str, list[set[str]]] = {
    "data": [
        {"codec", "manifest", "samples", "av2_submission", "filters", "statistics"},  # one sample <-> bytes; the plan and manifest; scene -> samples; the AV2 submission file; which raw samples training reads; what samples look like
        {"windows", "stream"},  # crowd samples (over samples); shards -> Batch (over codec)
        {"writer"},  # shards on one executor interface
        {"build"},  # one dataset builder per source
        {"prepare"},  # the synthetic dataset a root should hold: reuse, resume or regenerate
        {"datamodule"},  # Lightning
        {"__init__"},
    ],
    "sources/synthetic": [
        {"config"},  # the knobs
        {"layout", "compliance"},  # the road; the statistics of a scene
        {"traffic", "pedestrians"},  # who drives where and how; the context pedestrians
        {"simulation"},  # how they move
        {"world"},  # the scene
        {"oracle"},  # the futures the world could have produced (re-simulates a world's vehicle)
        {"__init__"},
    ],
    "sources/argoverse2": [{"errors"}, {"tracks", "map_archive"}, {"scenario"}, {"__init__"}],
}
"""Inside these packages a module imports only those of the rows above it (README "Layers", below the picture)."""
MODULES = sorted(p for p in PACKAGE.rglob("*.py"))


def part(module: str) -> str:
    """``scgan_zoo.data.codec`` -> ``data``; ``scgan_zoo`` -> ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def imports(path: Path) -> list[tuple[str, list[str], int]]:
    """(module, imported names, line) of every ``scgan_zoo`` import in ``path``, function-level ones included."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "scgan_zoo":
            out.append((node.module, [a.name for a in node.names], node.lineno))
        elif isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names if a.name.split(".")[0] == "scgan_zoo"]
    return out


def test_every_package_part_has_a_layer() -> None:
    parts = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in MODULES}
    assert parts <= set(LEVEL), sorted(parts - set(LEVEL))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_go_downwards_and_never_to_private_names(path: Path) -> None:
    here = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
    for module, names, line in imports(path):
        there = part(module)
        assert LEVEL[there] <= LEVEL[here], f"{path.name}:{line} imports {module} (layer of {there} is above {here})"
        private = [n for n in names if n.startswith("_")]
        assert not private or there == here, f"{path.name}:{line} imports private {private} from {module}"


@pytest.mark.parametrize("folder", sorted(INNER_ORDER))
def test_every_module_of_an_ordered_package_has_a_place(folder: str) -> None:
    names = {p.stem for p in (PACKAGE / folder).glob("*.py")}
    placed = set().union(*INNER_ORDER[folder])
    assert names == placed, sorted(names ^ placed)


@pytest.mark.parametrize("path", [p for f in sorted(INNER_ORDER) for p in sorted((PACKAGE / f).glob("*.py"))],
                         ids=lambda p: str(p.relative_to(PACKAGE)))
def test_modules_of_an_ordered_package_import_only_those_above_them(path: Path) -> None:
    folder = str(path.parent.relative_to(PACKAGE))
    level = {name: i for i, names in enumerate(INNER_ORDER[folder]) for name in names}
    prefix = ["scgan_zoo", *folder.split("/")]
    for module, names, line in imports(path):
        parts = module.split(".")
        if parts[: len(prefix)] != prefix:
            continue
        # ``from <package> import x`` names modules; ``from <package>.x import y`` names x
        for there in ([parts[len(prefix)]] if len(parts) > len(prefix) else [n for n in names if n in level]):
            assert level[there] < level[path.stem], f"{folder}/{path.name}:{line} imports {there} (not above {path.stem})"
