"""Capture tests: ``FUSEPOSE_SHARED_DATA`` may point at the real recordings when the checkout has
no ``../shared`` beside it (a worktree elsewhere); they skip when neither is there."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    env = os.environ.get("FUSEPOSE_SHARED_DATA")
    root = Path(env) if env else SHARED_DATA
    if not root.is_dir():
        pytest.skip(f"real data not available: {root} is absent (fresh clone)")
    return root
