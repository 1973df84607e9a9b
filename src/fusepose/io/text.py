"""Reading an input text file with errors that name it (the one place readers open files)."""

from __future__ import annotations

from os import PathLike
from pathlib import Path

from fusepose.io.errors import FormatError


def read_text(path: str | PathLike[str], what: str = "text file") -> str:
    """The UTF-8 text of ``path`` (a leading byte-order mark dropped).

    Raises:
        FormatError: ``path`` is missing, a directory, unreadable, or not UTF-8 (naming the line
            of the first bad byte); ``what`` says what the file should have been.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise FormatError(f"{path}: is a directory, not a {what}") from None
    except OSError as e:
        raise FormatError(f"{path}: cannot read: {e.strerror or e}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise FormatError(f"{path}:{line}: not UTF-8 text (byte {e.start}): not a {what}") from None
