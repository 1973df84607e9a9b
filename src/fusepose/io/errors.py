"""The error every reader raises on a malformed file."""

from __future__ import annotations


class FormatError(ValueError):
    """A malformed input file; the message starts with ``path:line:`` (and the column, or the
    camera or field, where one is known)."""
