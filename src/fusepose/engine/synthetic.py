"""Deprecated: moved to :mod:`fusepose.data.synthetic.random_poses` (this path goes in 0.3)."""

from fusepose._compat import alias_module

alias_module(__name__, "fusepose.data.synthetic.random_poses")
