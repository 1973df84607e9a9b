"""XML files whose elements know their line: the rig readers' errors name it.

:class:`LinedXml` feeds the standard library's :mod:`xml.etree.ElementTree` pull parser line by
line (a local calibration file, not untrusted input: ``defusedxml`` is not needed) and keeps the
line each start tag ends on; :meth:`LinedXml.number` reads a numeric attribute with an error
naming the file, the line, the camera and the attribute. :func:`root_is` tells a file's kind by
its root element without parsing it.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

from fusepose.io.errors import FormatError
from fusepose.io.text import read_bytes


def root_is(path: Path, tag: bytes) -> bool:
    """Whether the XML file ``path`` starts with the element ``tag`` (``b"<Cameras"``), read from
    its first 4 kB past a byte-order mark, the declaration and comments; False if unreadable."""
    try:
        with path.open("rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    head = re.sub(rb"<\?.*?\?>|<!--.*?-->", b"", head.removeprefix(b"\xef\xbb\xbf"), flags=re.S)
    return head.lstrip().startswith(tag)


class LinedXml:
    """An XML file's elements with the line each start tag ends on."""

    def __init__(self, path: Path, what: str) -> None:
        data = read_bytes(path, what)
        self.path = path
        self.text = data.decode("utf-8", errors="replace").splitlines()
        self.line_of: dict[ET.Element, int] = {}
        parser = ET.XMLPullParser(events=("start",))
        root = None
        try:
            for n, chunk in enumerate(data.splitlines(keepends=True), start=1):
                parser.feed(chunk)
                for _, elem in parser.read_events():
                    self.line_of[elem] = n
                    root = elem if root is None else root
            parser.close()
        except ET.ParseError as e:
            line, col = e.position
            msg = re.sub(r": line \d+, column \d+$", "", str(e))
            raise FormatError(f"{path}:{line}:{col + 1}: invalid XML: {msg}") from None
        except (LookupError, ValueError) as e:  # an encoding Python lacks, or a multi-byte one
            raise FormatError(f"{path}:1: cannot read the XML: {e}") from None
        if root is None:
            raise FormatError(f"{path}:1: empty: no XML element")
        self.root = root

    def where(self, elem: ET.Element, name: str, camera: str) -> str:
        """``file:line: camera 'id': <tag>`` of attribute ``name`` of ``elem``."""
        return f"{self.path}:{self.attr_line(elem, name)}: camera {camera!r}: <{elem.tag}>"

    def attr_line(self, elem: ET.Element, name: str) -> int:
        """The line of ``name=`` in ``elem``'s start tag (attributes over several lines)."""
        end = self.line_of.get(elem, 1)
        pattern = re.compile(rf"(^|\s){re.escape(name)}\s*=")
        for n in range(end, max(end - 40, 0), -1):
            if pattern.search(self.text[n - 1]):
                return n
        return end

    def number(
        self, elem: ET.Element, name: str, camera: str, default: float | None = None
    ) -> float:
        value = elem.get(name)
        if value is None and default is not None:
            return default
        where = self.where(elem, name, camera)
        if value is None:
            raise FormatError(f"{where} has no '{name}'")
        try:
            number = float(value)
        except ValueError:
            raise FormatError(f"{where} '{name}' must be a number, got {value!r}") from None
        if not math.isfinite(number):
            raise FormatError(f"{where} '{name}' is not finite ({value!r})")
        return number
