"""The Bayesian ERFNet: architecture, MC-dropout inference and checkpoints.

Presets live in ``semial.model.presets`` and are not imported here: they bundle training
settings, and ``semial.training`` itself builds on this package.
"""

from semial.model.checkpoint import Checkpoint, CheckpointError, load_checkpoint, save_checkpoint
from semial.model.erfnet import ERFNet, ERFNetConfig, mc_dropout, seeded, stack_inputs
from semial.model.inference import MCDropoutConfig, Prediction, Predictor, predict

__all__ = [
    "Checkpoint",
    "CheckpointError",
    "ERFNet",
    "ERFNetConfig",
    "MCDropoutConfig",
    "Prediction",
    "Predictor",
    "load_checkpoint",
    "mc_dropout",
    "predict",
    "save_checkpoint",
    "seeded",
    "stack_inputs",
]
