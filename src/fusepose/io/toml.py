"""TOML files (rigs, calibrations, configs) read with :mod:`tomllib` (``tomli`` on Python 3.10).

The parser is the standard library's; the one thing it does not give is where a key stands, which
error messages about a *valid* file need ("cam01.matrix must be 3x3" at the right line).
:func:`key_lines` finds those lines with a scan of table headers and ``key =`` lines; it locates,
it never parses values.
"""

from __future__ import annotations

import re
import sys
from os import PathLike
from pathlib import Path
from typing import Any

from fusepose.io.errors import FormatError
from fusepose.io.text import read_text

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

_TABLE = re.compile(r"\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$")
_KEY = re.compile(r"\s*([A-Za-z0-9_\-]+|\"[^\"]*\"|'[^']*')\s*=")
_AT = re.compile(r"\(at line (\d+), column (\d+)\)")


def _unquote(name: str) -> str:
    return ".".join(part.strip().strip("\"'") for part in name.split("."))


def key_lines(text: str) -> dict[str, int]:
    """``{"table": line, "table.key": line, "key": line}`` (1-based) of a TOML text."""
    lines: dict[str, int] = {"": 1}
    table = ""
    depth = 0  # open brackets of a multi-line array: its lines hold no keys
    for n, line in enumerate(text.splitlines(), start=1):
        if depth == 0:
            m = _TABLE.match(line)
            if m:
                table = _unquote(m.group(1))
                lines.setdefault(table, n)
                continue
            m = _KEY.match(line)
            if m:
                key = _unquote(m.group(1))
                lines.setdefault(f"{table}.{key}" if table else key, n)
        code = line.split("#", 1)[0]
        depth = max(0, depth + code.count("[") - code.count("]"))
    return lines


def parse_toml(text: str, path: str | PathLike[str]) -> tuple[dict[str, Any], dict[str, int]]:
    """Parse a TOML text: ``(tables, lines)``.

    ``tables`` maps each top-level table name to its dict; top-level keys that are not tables go
    into the ``""`` table (absent when there are none). ``lines`` maps each table name, and each
    ``"table.key"``, to its (first) line number. Invalid TOML raises :class:`FormatError` as
    ``path:line:column: message``.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        msg = str(e)
        m = _AT.search(msg)
        where = f"{path}:{m.group(1)}:{m.group(2)}" if m else f"{path}:1"
        raise FormatError(f"{where}: invalid TOML: {_AT.sub('', msg).strip()}") from None
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    top = {k: v for k, v in data.items() if not isinstance(v, dict)}
    if top:
        tables[""] = top
    return tables, key_lines(text)


def read_toml(path: str | PathLike[str]) -> tuple[dict[str, Any], dict[str, int]]:
    """Read and parse a TOML file: see :func:`parse_toml`. Names the file on any failure."""
    path = Path(path)
    text = read_text(path, "TOML file")
    return parse_toml(text, path)
