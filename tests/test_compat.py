"""The module paths before the 0.2 restructure still import, with a deprecation warning."""

import importlib
import sys

import pytest

MOVED = {
    "fusepose.cameras": "fusepose.geometry.cameras",
    "fusepose.triangulation": "fusepose.geometry.triangulation",
    "fusepose.heatmaps": "fusepose.models.heatmaps",
    "fusepose.losses": "fusepose.models.losses",
    "fusepose.rigs": "fusepose.io.rigs",
    "fusepose.metrics": "fusepose.evaluation.metrics",
    "fusepose.experiment": "fusepose.evaluation.studio",
}


@pytest.mark.parametrize("old, new", sorted(MOVED.items()))
def test_old_path_is_the_new_module_with_a_warning(old, new):
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"{old} moved to {new}"):
        module = importlib.import_module(old)
    assert module is importlib.import_module(new)


def test_io_formats_keeps_its_names():
    sys.modules.pop("fusepose.io_formats", None)
    with pytest.warns(DeprecationWarning, match="io_formats was split"):
        old = importlib.import_module("fusepose.io_formats")
    from fusepose.io.errors import FormatError
    from fusepose.io.trc import read_trc

    assert old.FormatError is FormatError and old.read_trc is read_trc


def test_evaluation_package_keeps_its_names():
    from fusepose.evaluation import ExperimentResult, compute_metrics, mpjpe
    from fusepose.evaluation.results import ExperimentResult as moved

    assert ExperimentResult is moved and callable(compute_metrics) and callable(mpjpe)
