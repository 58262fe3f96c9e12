"""The mission row: metrics.csv's columns, state.json's keys and the TensorBoard scalars
all come from its fields."""

from dataclasses import fields

from semial.campaign.records import METRICS_COLUMNS, SCALARS, MissionRow

ROW = MissionRow(
    mission=2,
    planner="frontier",
    strategy="semi",
    seed=1,
    human_images=12,
    human_pixels=700,
    pseudo_pixels=3000,
    train_images=40,
    train_steps=400,
    miou=0.61234,
    accuracy=0.8,
    ece=0.05,
    flight_time_s=88.0,
    human_clicks=0,
    human_seconds=1680.0,
    validation_images=8,
    validation_pixels=320000,
    validation_seconds=0.0,
    pseudo_accuracy=0.95,
    wall_time_s=61.5,
    train_time_s=40.2,
    images=30,
    iou=[0.5, None, 0.7],
    pseudo_confusion=[[3, 1], [0, 4]],
    eval_mious=[0.6, 0.63],
    eval_miou=0.61411,
    eval_train_time_s=80.5,
)


def test_metrics_csv_keeps_its_columns_in_their_order():
    # the file format of every committed run folder: a change here breaks their readers
    assert METRICS_COLUMNS == (
        "mission", "planner", "strategy", "seed", "human_images", "human_pixels",
        "pseudo_pixels", "train_images", "train_steps", "miou", "accuracy", "ece",
        "flight_time_s", "human_clicks", "human_seconds", "validation_images",
        "validation_pixels", "validation_seconds", "pseudo_accuracy",
    )  # fmt: skip


def test_state_json_keeps_every_field_and_tensorboard_the_tagged_ones():
    row = ROW.to_dict()
    assert list(row) == [f.name for f in fields(MissionRow)]
    assert row["iou"] == [0.5, None, 0.7] and row["pseudo_confusion"] == [[3, 1], [0, 4]]
    assert set(METRICS_COLUMNS) < set(row)  # wall times, iou lists: state.json only
    assert SCALARS["metrics/miou"] == "miou" and SCALARS["time/wall_time_s"] == "wall_time_s"
    assert set(SCALARS.values()) <= set(row) and "iou" not in SCALARS.values()
    assert MissionRow(**row) == ROW
