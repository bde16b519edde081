"""Reading YAML for scenario files, run configs and ``--set KEY=VALUE``.

PyYAML implements YAML 1.1, which reads ``1e-3`` (no dot) as the string ``"1e-3"``. Here
numbers in scientific notation are floats, as in YAML 1.2 and Python: ``1e-3``, ``5E+2``,
``-2.5e-4``. Everything else is ``yaml.safe_load``, with the limits a file from anywhere
needs: at most ``MAX_BYTES`` of text, ``MAX_DEPTH`` levels of nesting and ``MAX_NODES``
values once every alias is expanded (a 427-byte file of nested aliases otherwise expands
to gigabytes), checked before anything is built; a key given twice in one mapping is an
error, not silently the last one. A malformed or over-limit file raises ``ValueError``
naming the file and the line.

:func:`load_json_file` reads a JSON scenario file with the same limits (size, nesting,
duplicate keys).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import yaml

_FLOAT = re.compile(
    r"""^(?:
     [-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


MAX_BYTES = 1 << 20
"""Largest YAML text [bytes] (1 MiB; a scenario file or run config is a few kB)."""
MAX_DEPTH = 64
"""Deepest nesting of mappings and lists."""
MAX_NODES = 100_000
"""Most values (scalars, mappings, lists) of a document with every alias expanded."""


def _check_expanded(root: yaml.Node) -> None:
    """ValueError (via yaml.YAMLError) when the document under ``root``, every alias
    expanded, is deeper than MAX_DEPTH or larger than MAX_NODES; shared nodes are counted
    once per use without being expanded, so the check itself stays cheap."""
    size: dict[int, int] = {}
    depth: dict[int, int] = {}
    stack: list[tuple[yaml.Node, bool, int]] = [(root, False, 1)]  # (node, done, level)
    while stack:
        node, done, level = stack.pop()
        key = id(node)
        if key in size and not done:
            continue
        children: list[yaml.Node] = []
        if isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        elif isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        if not done:
            if level > MAX_DEPTH:  # (a long flat list is not deep)
                raise yaml.YAMLError(f"nesting deeper than {MAX_DEPTH} levels")
            stack.append((node, True, level))
            stack.extend((c, False, level + 1) for c in children if id(c) not in size)
            continue
        size[key] = 1 + sum(size[id(c)] for c in children)
        depth[key] = 1 + max((depth[id(c)] for c in children), default=0)
        if depth[key] > MAX_DEPTH:
            raise yaml.YAMLError(f"nesting deeper than {MAX_DEPTH} levels")
        if size[key] > MAX_NODES:
            raise yaml.YAMLError(f"more than {MAX_NODES} values once its aliases are expanded")


class Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that also reads ``1e-3`` as a float, refuses duplicate keys and
    documents past the limits of the module docstring."""

    def compose_document(self) -> yaml.Node:  # type: ignore[override]
        node = super().compose_document()
        _check_expanded(node)
        return node

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:  # type: ignore[override]
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
                seen.add(key)
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None, None, f"unhashable key {key!r}", key_node.start_mark
                ) from None
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
        return super().construct_mapping(node, deep)


Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def loads(text: str, source: str = "<string>") -> Any:
    """Parse YAML ``text``; ValueError naming ``source`` (and the line) if malformed or past
    the limits (module docstring)."""
    if len(text) > MAX_BYTES:
        raise ValueError(
            f"{source}: {len(text)} characters, more than the {MAX_BYTES} a YAML file may have here"
        )
    try:
        return yaml.load(text, Loader=Loader)  # noqa: S506 - a SafeLoader subclass
    except RecursionError:
        raise ValueError(f"{source}: not valid YAML: nesting too deep") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ValueError(f"{source}: not valid YAML{where}: {problem}") from None


def _read_text(p: Path) -> str:
    """The text of ``p``; ValueError naming it if missing, unreadable or not UTF-8."""
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"{p}: file not found") from None
    except IsADirectoryError:
        raise ValueError(f"{p}: is a directory, not a file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: cannot be read ({exc.__class__.__name__}: {exc})") from None


def load_file(path: str | Path) -> Any:
    """Parse a YAML file; ValueError naming the file if it is missing, unreadable or
    malformed."""
    p = Path(path)
    return loads(_read_text(p), str(p))


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _depth(data: Any) -> int:
    """Levels of nesting of a parsed document (1 for a scalar), without recursion."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        node, level = stack.pop()
        deepest = max(deepest, level)
        if isinstance(node, dict):
            stack.extend((v, level + 1) for v in node.values())
        elif isinstance(node, list):
            stack.extend((v, level + 1) for v in node)
    return deepest


def load_json_file(path: str | Path) -> Any:
    """Parse a JSON file with the limits of YAML files (``MAX_BYTES`` of text,
    ``MAX_DEPTH`` levels of nesting, no key twice in one object); ValueError naming the
    file (and the line, where the parser knows it) if it is missing, unreadable,
    malformed or over a limit."""
    p = Path(path)
    text = _read_text(p)
    if len(text) > MAX_BYTES:
        raise ValueError(
            f"{p}: {len(text)} characters, more than the {MAX_BYTES} a JSON file may have here"
        )
    try:
        data = json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise ValueError(
            f"{p}: not valid JSON (line {exc.lineno}, column {exc.colno}): {exc.msg}"
        ) from None
    except RecursionError:
        raise ValueError(f"{p}: not valid JSON: nesting deeper than {MAX_DEPTH} levels") from None
    except ValueError as exc:  # a duplicate key; an integer of too many digits
        raise ValueError(f"{p}: not valid JSON: {exc}") from None
    if _depth(data) > MAX_DEPTH:
        raise ValueError(f"{p}: not valid JSON: nesting deeper than {MAX_DEPTH} levels")
    return data


__all__ = ["MAX_BYTES", "MAX_DEPTH", "MAX_NODES", "Loader", "load_file", "load_json_file", "loads"]
