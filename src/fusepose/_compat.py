"""Old module paths kept importable for one release after the 0.2 restructure.

Each old module (``fusepose.cameras``, ``fusepose.metrics``, ...) is a two-line file that calls
:func:`alias_module`: importing it warns once with a :class:`DeprecationWarning` naming the new
path, and the old name then *is* the new module (``fusepose.cameras is fusepose.geometry.cameras``),
so every attribute, class identity and ``isinstance`` check carries over.
"""

from __future__ import annotations

import importlib
import sys
import warnings


def alias_module(old: str, new: str) -> None:
    """Make ``sys.modules[old]`` the module ``new``, with a deprecation warning."""
    warnings.warn(
        f"{old} moved to {new}; the old path will be removed in fusepose 0.3",
        DeprecationWarning,
        stacklevel=3,
    )
    sys.modules[old] = importlib.import_module(new)
