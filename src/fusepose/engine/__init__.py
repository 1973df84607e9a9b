"""Training and evaluation: configs and presets, data, checkpoints, the loop, distributed runs."""

from fusepose.engine.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from fusepose.engine.config import (
    PRESETS,
    DataConfig,
    ModelConfig,
    OptimConfig,
    TrainConfig,
    load_config,
    override,
    preset,
    save_config,
)
from fusepose.engine.evaluate import evaluate_model
from fusepose.engine.trainer import TrainResult, build_model, run_training

__all__ = [
    "PRESETS",
    "CheckpointError",
    "DataConfig",
    "ModelConfig",
    "OptimConfig",
    "TrainConfig",
    "TrainResult",
    "build_model",
    "evaluate_model",
    "load_checkpoint",
    "load_config",
    "override",
    "preset",
    "run_training",
    "save_checkpoint",
    "save_config",
]
