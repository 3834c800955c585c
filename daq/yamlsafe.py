"""The one way the package reads YAML files: bounded in size, depth and alias expansion.

Campaign, calibration, servo, agent, floor-plan and simulator files are read with
`read_yaml_file` / `load_yaml`. Each refuses, with a one-line `YamlError` that names the source
(and the line where there is one): a file larger than `MAX_BYTES`; bytes that are not UTF-8;
nesting deeper than `MAX_DEPTH` (PyYAML's composer recurses once per level, so thousands of `[`
would otherwise end in `RecursionError`); more than `MAX_ALIASES` aliases, or aliases whose
expansion exceeds `MAX_EXPANDED_NODES` nodes (the "billion laughs" bomb: a 1 KB file that
expands to millions of nodes when anything walks it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from daq.errors import ConfigError

MAX_BYTES = 4 * 1024 * 1024
MAX_DEPTH = 64
MAX_ALIASES = 1000
MAX_EXPANDED_NODES = 200_000


class YamlError(ConfigError, ValueError):
    """A YAML file that cannot be read safely: unreadable, too big, not UTF-8, too deep, a bomb,
    or not valid YAML. The message starts with `source[:line]:`."""


def read_yaml_text(path: str | Path, *, what: str = "YAML file") -> str:
    """The text of a YAML file, checked for size and UTF-8 (a UTF-8 byte-order mark is dropped)."""
    p = Path(path)
    try:
        with p.open("rb") as handle:
            data = handle.read(MAX_BYTES + 1)
    except OSError as exc:
        raise YamlError(f"{p}: cannot read {what}: {exc.strerror or exc}") from exc
    if len(data) > MAX_BYTES:
        raise YamlError(f"{p}: {what} is larger than {MAX_BYTES // (1024 * 1024)} MiB; "
                        f"is it the right file?")
    return decode_yaml_bytes(data, source=str(p), what=what)


def decode_yaml_bytes(data: bytes, *, source: str, what: str = "YAML file") -> str:
    """UTF-8 text of `data`, or a `YamlError` saying where the first bad byte is."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise YamlError(f"{source}:{line}: {what} is not UTF-8 text (byte 0x{data[exc.start]:02x} "
                        f"at offset {exc.start}); save it as UTF-8") from None


class _BoundedLoader(yaml.SafeLoader):
    """A SafeLoader whose composer counts depth and aliases as it goes."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                mark = self.peek_event().start_mark
                raise _Limit(mark, f"more than {MAX_ALIASES} aliases")
            return super().compose_node(parent, index)
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise _Limit(self.peek_event().start_mark, f"nested deeper than {MAX_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _Limit(Exception):
    def __init__(self, mark: Any, problem: str) -> None:
        super().__init__(problem)
        self.mark = mark
        self.problem = problem


def _expanded_size(root: yaml.Node) -> int:
    """Nodes in the tree `root` stands for once every alias is expanded (shared nodes counted
    every time they are reached), stopping early past the limit."""
    sizes: dict[int, int] = {}
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        if id(node) in sizes:
            continue
        if isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        elif isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        else:
            sizes[id(node)] = 1
            continue
        if children_done:
            total = 1 + sum(sizes.get(id(c), 0) for c in children)
            sizes[id(node)] = min(total, MAX_EXPANDED_NODES + 1)
        else:
            stack.append((node, True))
            stack.extend((c, False) for c in children if id(c) not in sizes)
    return sizes[id(root)]


def compose_yaml(text: str, *, source: str) -> tuple[Any, yaml.Node | None]:
    """(data, node) of one YAML document: the Python value and its node tree (for line numbers)."""
    loader = _BoundedLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None, None
        if _expanded_size(node) > MAX_EXPANDED_NODES:
            raise YamlError(f"{source}:{node.start_mark.line + 1}: aliases expand to more than "
                            f"{MAX_EXPANDED_NODES} nodes; refusing the file")
        return loader.construct_document(node), node
    except _Limit as exc:
        raise YamlError(f"{source}:{exc.mark.line + 1}: {exc.problem}; refusing the file") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else 1
        raise YamlError(f"{source}:{line}: not valid YAML: {exc.problem or exc.context}") from None
    except yaml.YAMLError as exc:
        raise YamlError(f"{source}: not valid YAML: {exc}") from None
    except RecursionError:  # a construct deeper than the stack despite the depth limit
        raise YamlError(f"{source}: nested too deeply; refusing the file") from None
    finally:
        loader.dispose()


def load_yaml(text: str, *, source: str) -> Any:
    """The Python value of one YAML document `text` (None when empty), within the limits."""
    return compose_yaml(text, source=source)[0]


def read_yaml_file(path: str | Path, *, what: str = "YAML file") -> Any:
    """Read and parse a YAML file within the limits; None when it is empty."""
    return load_yaml(read_yaml_text(path, what=what), source=str(path))
