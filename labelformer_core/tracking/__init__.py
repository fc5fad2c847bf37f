"""The paper's online tracker (supp. B), its offline passes (fragments, filters, one consistent box per track), and the association of tracks with ground truth (supp. C)."""

from labelformer_core.tracking.tracker import FrameDetections, Track, TrackerConfig, track_objects

__all__ = ["FrameDetections", "Track", "TrackerConfig", "track_objects"]
