"""``fusepose.io.text.array_json``: arrays as compact JSON, ``null`` where not finite, the same
numbers as ``json`` writes them."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from fusepose.io.text import array_json


def test_floats_read_back_exactly_with_null_where_not_finite() -> None:
    a = np.random.default_rng(0).normal(size=(5, 4, 3)) * 1e3
    a[1, 2, 0], a[3, 0, 1], a[4, 3, 2] = np.nan, np.inf, -np.inf
    back = json.loads(array_json(a))
    assert back[1][2][0] is None and back[3][0][1] is None and back[4][3][2] is None
    ok = np.isfinite(a)
    got = np.array([[[math.nan if v is None else v for v in p] for p in f] for f in back])
    assert np.array_equal(got[ok], a[ok])  # repr round trip: bit exact


def test_rounding_ints_bools_tensors_and_empty() -> None:
    assert array_json(np.array([1.26, -0.04]), decimals=1) == "[1.3,-0.0]"
    assert array_json(torch.tensor([[1, 2], [3, 4]])) == "[[1,2],[3,4]]"
    assert array_json(np.array([True, False])) == "[true,false]"
    assert array_json(np.zeros((0, 3))) == "[]"
    assert json.loads(array_json(torch.tensor(float("nan")))) is None


@pytest.mark.parametrize("text", ["NaN", "Infinity"])
def test_no_non_finite_token_is_left(text: str) -> None:
    big = np.full((100, 3), np.nan)
    big[::2] = np.inf
    assert text not in array_json(big)
