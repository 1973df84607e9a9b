"""Shared test fixtures, and the Hypothesis profiles: ``HYPOTHESIS_PROFILE=ci`` (set by
``.ci/run``) draws the same examples on every run, so CI checks what was tested; locally each
run draws new ones."""

import os
from pathlib import Path

import pytest
from hypothesis import settings

from helpers import SHARED_DATA

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.fixture
def shared_data() -> Path:
    """The real recordings (``../shared/data`` beside the checkout, or the folder
    ``FUSEPOSE_SHARED_DATA`` names); skips the test when the folder is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not available: {SHARED_DATA} is absent (fresh clone)")
    return SHARED_DATA


@pytest.fixture
def pose2sim_demo(shared_data: Path) -> Path:
    """The real 4-camera Pose2Sim demo capture; skips when it is absent."""
    root = shared_data / "multiview" / "pose2sim_demo"
    if not root.is_dir():
        pytest.skip(f"{root} is absent")
    return root


@pytest.fixture(autouse=True)
def _single_thread_for_training_tests(request):
    """One intra-op thread for the model and engine tests: the CI machine's cores are shared,
    and oversubscribed BLAS/conv threads make small training steps many times slower."""
    parts = request.node.path.parts
    if "models" not in parts and "engine" not in parts:
        yield
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
