"""Deprecated: split into :mod:`fusepose.io.openpose`, :mod:`fusepose.io.trc`,
:mod:`fusepose.io.toml` and :mod:`fusepose.io.errors` (this path goes in 0.3)."""

import warnings

from fusepose.io.errors import FormatError
from fusepose.io.openpose import BODY_25B, read_openpose_json
from fusepose.io.toml import parse_toml
from fusepose.io.trc import TrcData, read_trc

__all__ = ["BODY_25B", "FormatError", "TrcData", "parse_toml", "read_openpose_json", "read_trc"]

warnings.warn(
    "fusepose.io_formats was split into fusepose.io.openpose/.trc/.toml/.errors; "
    "the old path will be removed in fusepose 0.3",
    DeprecationWarning,
    stacklevel=2,
)
