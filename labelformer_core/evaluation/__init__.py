"""The paper's metrics (§4): track-level IoU, mean IoU, RC@alpha, static/dynamic split; detection AP."""

from labelformer_core.evaluation.metrics import (
    RECALL_THRESHOLDS,
    average_precision,
    detection_ap,
    is_static,
    summarize_tracks,
    track_iou,
)

__all__ = [
    "RECALL_THRESHOLDS",
    "average_precision",
    "detection_ap",
    "is_static",
    "summarize_tracks",
    "track_iou",
]
