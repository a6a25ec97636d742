"""From videos to a landmarks corpus: 68-point face tracking (the paper's first stage)."""

from lipsync_studio.pipeline.tracking.tracker import INSTALL_HINT, FaceTrack, FaceTracker, load_models
from lipsync_studio.pipeline.tracking.videos import TrackSummary, to_constant_rate, track_many, track_video

__all__ = [
    "INSTALL_HINT",
    "FaceTrack",
    "FaceTracker",
    "TrackSummary",
    "load_models",
    "to_constant_rate",
    "track_many",
    "track_video",
]
