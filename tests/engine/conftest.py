"""One intra-op thread for these tests: the CI machine's cores are shared, and oversubscribed
BLAS/conv threads make small training steps many times slower."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _single_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
