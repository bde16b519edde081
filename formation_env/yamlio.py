"""Reading YAML for scenario files, run configs and ``--set KEY=VALUE``.

PyYAML implements YAML 1.1, which reads ``1e-3`` (no dot) as the string ``"1e-3"``. Here
numbers in scientific notation are floats, as in YAML 1.2 and Python: ``1e-3``, ``5E+2``,
``-2.5e-4``. Everything else is ``yaml.safe_load``. A malformed file raises ``ValueError``
naming the file and the line.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

_FLOAT = re.compile(r"""^(?:
     [-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X)


class Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that also reads ``1e-3`` as a float."""


Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def loads(text: str, source: str = "<string>") -> Any:
    """Parse YAML ``text``; ValueError naming ``source`` (and the line) if malformed."""
    try:
        return yaml.load(text, Loader=Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ValueError(f"{source}: not valid YAML{where}: {problem}") from None


def load_file(path: str | Path) -> Any:
    """Parse a YAML file; ValueError naming the file if it is missing, unreadable or
    malformed."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ValueError(f"{p}: file not found") from None
    except IsADirectoryError:
        raise ValueError(f"{p}: is a directory, not a file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: cannot be read ({exc.__class__.__name__}: {exc})") from None
    return loads(text, str(p))


__all__ = ["Loader", "load_file", "loads"]
