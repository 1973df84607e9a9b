"""User errors of every ``fusepose`` command: one line on stderr, exit code 2, no traceback.

A user error is a bad input (a file, an option), not a bug of fusepose: the readers raise
:class:`~fusepose.io.errors.FormatError` (a ``ValueError``) naming the file and line, the
commands ``ValueError`` naming the option, the system ``OSError`` naming the file. Anything else
(a ``TypeError``, a ``KeyError``...) is a bug and keeps its traceback.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import typer

#: Exit code of a user error (typer's own for a bad option).
USER_ERROR = 2


def one_line(err: BaseException) -> str:
    """The message of ``err`` on one line; an ``OSError`` as ``file: reason``."""
    if isinstance(err, OSError) and err.filename is not None:
        text = f"{err.filename}: {err.strerror or err}"
        if err.filename2 is not None:
            text += f" ({err.filename2})"
    elif isinstance(err, UnicodeDecodeError):
        text = f"not UTF-8 text (byte {err.start}): {err.reason}"
    else:
        text = str(err) or type(err).__name__
    return " ".join(part.strip() for part in text.splitlines() if part.strip())


@contextmanager
def user_errors(*extra: type[BaseException]) -> Iterator[None]:
    """Turn ``ValueError``, ``OSError`` and ``extra`` raised in the block into ``error: ...`` and
    exit code :data:`USER_ERROR`."""
    try:
        yield
    except (ValueError, OSError, *extra) as err:
        typer.echo(f"error: {one_line(err)}", err=True)
        raise typer.Exit(code=USER_ERROR) from None
