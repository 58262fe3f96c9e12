"""Training data (samples with label sources, augmentation) and the training loop."""

from semial.training.dataset import (
    IGNORE_INDEX,
    SOURCE_HUMAN,
    SOURCE_NONE,
    SOURCE_PSEUDO,
    LabelCost,
    LabelledSet,
    Sample,
    augment,
    merge_labels,
)
from semial.training.trainer import TrainConfig, TrainResult, evaluate, train

__all__ = [
    "IGNORE_INDEX",
    "SOURCE_HUMAN",
    "SOURCE_NONE",
    "SOURCE_PSEUDO",
    "LabelCost",
    "LabelledSet",
    "Sample",
    "TrainConfig",
    "TrainResult",
    "augment",
    "evaluate",
    "merge_labels",
    "train",
]
