"""The layering of ../shared/spec/architecture.md as checks: imports only flow downward."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "daq"

# Top to bottom; a module may import only from layers below its own.
LAYERS = ("cli", "agent", "campaign", "localization", "sim", "devices", "report", "transport",
          "analysis", "mapping", "store", "protocols", "floorplan", "scale", "geometry", "clock",
          "yamlsafe", "errors")
# Pairs that must not meet even where the order would allow it: simulators and drivers meet
# only on a byte pipe.
APART = {("sim", "devices"), ("devices", "sim")}


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "daq" and len(parts) > 1 else None


def _imports() -> list[tuple[str, str, int, str]]:
    """(importing layer, file, line, imported module) for every daq import, also in functions."""
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        layer = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            else:
                continue
            out += [(layer, str(path.relative_to(PACKAGE)), node.lineno, n) for n in names]
    return out


DATA = ("examples", "firmware", "py.typed")  # package data, no Python modules


def test_package_data_folders_hold_no_modules() -> None:
    assert not [p for d in DATA for p in (PACKAGE / d).rglob("__init__.py")]


def test_every_module_belongs_to_a_layer() -> None:
    layers = {p.name.removesuffix(".py") for p in PACKAGE.iterdir()
              if p.name not in ("__init__.py", "__main__.py", "__pycache__", *DATA)}
    assert layers <= set(LAYERS), sorted(layers - set(LAYERS))


def test_imports_flow_downward() -> None:
    upward = [f"{f}:{line} imports {name}" for layer, f, line, name in _imports()
              if layer in LAYERS and (other := _layer(name)) in LAYERS and other != layer
              and LAYERS.index(other) < LAYERS.index(layer)]
    assert upward == []


@pytest.mark.parametrize("pair", sorted(APART))
def test_simulators_and_drivers_meet_only_on_a_pipe(pair: tuple[str, str]) -> None:
    a, b = pair
    crossing = [f"{f}:{line} imports {name}" for layer, f, line, name in _imports()
                if layer == a and _layer(name) == b]
    assert crossing == []


def test_localization_and_campaign_see_typed_events_not_packets() -> None:
    """Above the drivers, robots are known by their typed events (`daq.devices.events`)."""
    bad = [f"{f}:{line} imports {name}" for layer, f, line, name in _imports()
           if layer in ("localization", "campaign") and _layer(name) == "protocols"]
    assert bad == []


def test_protocols_are_pure() -> None:
    """Codecs import nothing of ours but each other and the exception root, and no I/O module."""
    io_modules = ("socket", "serial", "select", "subprocess", "threading", "os")
    bad = [f"{f}:{line} imports {name}" for layer, f, line, name in _imports()
           if layer == "protocols" and ((_layer(name) not in (None, "protocols", "errors"))
                                        or name.split(".")[0] in io_modules)]
    assert bad == []


def test_every_error_class_has_a_family() -> None:
    """Each exception class of the package derives from daq.errors.DaqError."""
    import importlib
    import inspect

    import click

    from daq.errors import DaqError

    loose = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        if rel.name == "__main__":
            continue
        module = importlib.import_module(".".join(rel.parts).removesuffix(".__init__"))
        for name, obj in vars(module).items():
            if (inspect.isclass(obj) and issubclass(obj, Exception) and obj.__module__ == module.__name__
                    and not name.startswith("_") and not issubclass(obj, DaqError)
                    and not issubclass(obj, click.ClickException)):  # the CLI's way to print one
                loose.append(f"{module.__name__}.{name}")
    assert loose == []


def test_no_import_cycles() -> None:
    """No module reaches itself through imports (module level or in functions)."""
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        modules[name] = path
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for module, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module, *(f"{node.module}.{alias.name}" for alias in node.names)]
            else:
                continue
            graph[module] |= {n for n in names if n in modules and n != module}
    cycles = []
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert cycles == []
