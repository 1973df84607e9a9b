"""Deprecated: moved to :mod:`fusepose.evaluation.studio` (this path goes in 0.3)."""

from fusepose._compat import alias_module

alias_module(__name__, "fusepose.evaluation.studio")
