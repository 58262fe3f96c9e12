"""One campaign: its config and presets, the loop of missions (fly, map, label, re-train,
evaluate), the world it flies in, its run folder and telemetry."""

from semial.campaign.campaign import CampaignResult, run_campaign
from semial.campaign.config import (
    PRESETS,
    CampaignConfig,
    EvaluationConfig,
    LabellingConfig,
    MissionConfig,
    PretrainConfig,
    campaign_preset,
    with_overrides,
)
from semial.campaign.records import METRICS_COLUMNS, MissionRow
from semial.campaign.run_folder import RunFolder, RunFolderError
from semial.campaign.tracking import CampaignCallback, Examples

__all__ = [
    "METRICS_COLUMNS",
    "MissionRow",
    "PRESETS",
    "CampaignCallback",
    "CampaignConfig",
    "CampaignResult",
    "EvaluationConfig",
    "Examples",
    "LabellingConfig",
    "MissionConfig",
    "PretrainConfig",
    "RunFolder",
    "RunFolderError",
    "campaign_preset",
    "run_campaign",
    "with_overrides",
]
