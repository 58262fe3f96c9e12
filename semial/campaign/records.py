"""The mission row: what one mission committed, as one typed record. The columns of
``metrics.csv``, the rows of ``state.json`` and the TensorBoard scalars all derive from its
fields, so a new figure is one field here.

Every count is cumulative over the campaign so far (``human_images``, ``human_pixels``,
``human_clicks``, ``human_seconds``); ``validation_*`` are the labels of the set that chose
the mission's weights (``validation = "dense"``: not part of the human figures;
``"held_out"``: part of them); ``pseudo_accuracy`` is the share of the training set's pseudo
labels that equal the simulator's truth (None without any; a measurement, never trained
on; ``pseudo_confusion`` is its whole confusion matrix).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

__all__ = ["METRICS_COLUMNS", "SCALARS", "MissionRow"]


def _metric(tag: str | None = None):
    """A field that is a column of metrics.csv (``tag``: and a TensorBoard scalar)."""
    return field(metadata={"csv": True, "tag": tag})


def _kept(tag: str | None = None):
    """A field kept in state.json only (``tag``: and a TensorBoard scalar)."""
    return field(metadata={"csv": False, "tag": tag})


@dataclass(frozen=True)
class MissionRow:
    """One mission's results, in the order of metrics.csv's columns."""

    mission: int = _metric()
    planner: str = _metric()
    """The planner's name as the config gives it."""
    strategy: str = _metric()
    """The labelling strategy's name as the config gives it."""
    seed: int = _metric()
    human_images: int = _metric("labels/human_images")
    """Images with any human label so far (``self``: its dense warm-up images)."""
    human_pixels: int = _metric("labels/human_pixels")
    pseudo_pixels: int = _metric("labels/pseudo_pixels")
    """Pseudo-labelled pixels of this mission's training set."""
    train_images: int = _metric()
    train_steps: int = _metric()
    miou: float = _metric("metrics/miou")
    """Test mIoU of the mission's model (the classes present in the test set)."""
    accuracy: float = _metric("metrics/accuracy")
    ece: float = _metric("metrics/ece")
    """Expected calibration error of the test predictions."""
    flight_time_s: float = _metric()
    human_clicks: int = _metric("labels/human_clicks")
    """Answered map segments so far (``clicks``)."""
    human_seconds: float = _metric("labels/human_seconds")
    """Human labelling effort so far by the config's cost model (``labelling.cost``)."""
    validation_images: int = _metric()
    validation_pixels: int = _metric()
    validation_seconds: float = _metric()
    pseudo_accuracy: float | None = _metric()
    wall_time_s: float = _kept("time/wall_time_s")
    """Wall seconds of the mission (a resumed training's earlier seconds included)."""
    train_time_s: float = _kept("time/train_time_s")
    images: int = _kept()
    """Images the mission captured."""
    iou: list[float | None] = _kept()
    """Test IoU per class of the config's class table (None: absent from the test set)."""
    pseudo_confusion: list[list[int]] | None = _kept()
    """Confusion matrix of the training set's pseudo labels against the truth."""
    eval_mious: list[float] | None = _kept()
    """Test mIoU of each evaluation re-training of this mission's training set
    (``evaluation.retrainings``); None: the mission has none."""
    eval_miou: float | None = _kept("metrics/eval_miou")
    """Mean test mIoU of the campaign's own re-training (``miou``) and the evaluation
    re-trainings: what the report scores the mission by where it is not None."""
    eval_train_time_s: float = _kept()
    """Wall seconds of the evaluation re-trainings (0 without)."""

    def to_dict(self) -> dict:
        """The row as state.json keeps it."""
        return asdict(self)


METRICS_COLUMNS = tuple(f.name for f in fields(MissionRow) if f.metadata["csv"])
"""Columns of metrics.csv before the per-class ``iou_<class>``: everything in them is
decided by the config and the seed."""

SCALARS = {f.metadata["tag"]: f.name for f in fields(MissionRow) if f.metadata["tag"]}
"""TensorBoard tag -> mission row field; each is logged at step = mission."""
