"""The paper's first stage: 68 facial feature points tracked in every video frame.

dlib's HOG face detector finds the face on the full frame every ``redetect`` frames, and its
68-point iBUG shape predictor (from ``face_recognition_models``) places the points in every
frame, inside the box of the last detection. The tracker follows the face the detector last
confirmed; when a re-detection cannot find it (after a closer look), it is gone, and every
frame until the detector finds a face again is a NaN row, never a guess. Both libraries are
the optional ``[tracking]`` extra and are imported only when a tracker is made.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from lipsync_studio.config import REDETECT
from lipsync_studio.errors import ParameterError, TrackingError

logger = logging.getLogger(__name__)

N_POINTS = 68
INSTALL_HINT = "face tracking needs dlib and its landmark model: pip install lipsync-studio[tracking]"
DETECT_FULL_BELOW = 720
"""Frames this tall or taller are downscaled for the detector (it costs per pixel)."""
DETECT_HEIGHT = 480
"""Height the detector sees of a downscaled frame; the points are placed at full resolution."""
CLOSER_LOOK_MARGIN = 0.5
"""When a re-detection misses the followed face, the detector looks again, upsampled, at its box
widened by this share of its size on each side; a miss there too means the face is gone."""
SAME_FACE_IOU = 0.3
"""A detection overlapping the followed face's box this much (intersection over union) is that face."""


def check_available() -> None:
    """Raise ``TrackingError`` with the install command when the tracking extra is missing."""
    try:
        import dlib  # noqa: F401
        import face_recognition_models  # noqa: F401
    except ImportError as exc:
        raise TrackingError(INSTALL_HINT) from exc


@functools.lru_cache(maxsize=1)
def load_models() -> tuple[Any, Any]:
    """(detector, shape predictor), loaded once per process.

    Raises
    ------
    TrackingError
        with the install command, when dlib or face_recognition_models is missing.
    """
    check_available()
    import dlib
    import face_recognition_models

    try:
        predictor = dlib.shape_predictor(face_recognition_models.pose_predictor_model_location())
    except RuntimeError as exc:
        raise TrackingError(
            f"the 68-point landmark model could not be loaded ({exc}); {INSTALL_HINT}"
        ) from exc
    return dlib.get_frontal_face_detector(), predictor


def to_gray(frame: np.ndarray) -> np.ndarray:
    """ITU-R 601 luma of an RGB frame, rounded to uint8, as the detector and predictor see it.

    Parameters
    ----------
    frame : np.ndarray [shape=(H, W, 3), uint8]

    Returns
    -------
    np.ndarray [shape=(H, W), uint8]
    """
    from PIL import Image

    return np.asarray(Image.fromarray(frame).convert("L"))


@dataclass(frozen=True)
class FaceTrack:
    """The points of one video, frame by frame.

    Attributes
    ----------
    landmarks : np.ndarray [shape=(T, 68, 2), float32], (x, y) in pixels of the full frame, NaN
        rows where no face was followed
    det_hits : np.ndarray [shape=(D,), int8], 1 where a detection ran and found the face
    det_frames : np.ndarray [shape=(D,), int32], the frame index of each detection
    """

    landmarks: np.ndarray
    det_hits: np.ndarray
    det_frames: np.ndarray

    @property
    def tracked(self) -> np.ndarray:
        """np.ndarray [shape=(T,), bool], frames with points."""
        return np.isfinite(self.landmarks[:, 0, 0])

    def jitter(self) -> float:
        """Median frame-to-frame movement of a point, in pixels (NaN with fewer than 2 tracked frames)."""
        step = np.linalg.norm(np.diff(self.landmarks.astype(np.float64), axis=0), axis=-1).mean(axis=1)
        step = step[np.isfinite(step)]
        return float(np.median(step)) if step.size else float("nan")


def _box_array(rect: Any) -> np.ndarray:
    return np.array([rect.left(), rect.top(), rect.right(), rect.bottom()], dtype=np.float64)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    if w <= 0 or h <= 0:
        return 0.0
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


class FaceTracker:
    """Track the 68 points of one face through a sequence of frames.

    Parameters
    ----------
    redetect : run the detector every this many frames while a face is followed (every frame
        while none is)
    """

    def __init__(self, *, redetect: int = REDETECT) -> None:
        if redetect < 1:
            raise ParameterError(f"--redetect must be 1 or more frames, got {redetect}")
        self.redetect = redetect

    def track(self, frames: Iterable[np.ndarray]) -> FaceTrack:
        """Track every frame of ``frames`` (RGB, np.ndarray [shape=(H, W, 3), uint8]).

        Returns
        -------
        FaceTrack
        """
        import dlib

        detector, predictor = load_models()
        rows: list[np.ndarray] = []
        hits: list[int] = []
        det_frames: list[int] = []
        nan_row = np.full((N_POINTS, 2), np.nan, dtype=np.float32)
        following = False
        box: np.ndarray | None = None
        anchor = 0
        for i, frame in enumerate(frames):
            gray = to_gray(frame)
            if not following or (i - anchor) % self.redetect == 0:
                det_frames.append(i)
                found = self._detect(detector, gray, box if following else None)
                if found is None and following:
                    assert box is not None
                    found = self._look_closer(detector, gray, box)
                hits.append(int(found is not None))
                if found is not None and not following:
                    anchor = i
                following, box = found is not None, found
            if box is None:
                rows.append(nan_row)
                continue
            rect = dlib.rectangle(*(int(round(v)) for v in box))
            shape = predictor(gray, rect)
            rows.append(np.array([(p.x, p.y) for p in shape.parts()], dtype=np.float32))
        landmarks = np.stack(rows) if rows else np.zeros((0, N_POINTS, 2), dtype=np.float32)
        return FaceTrack(
            landmarks=landmarks,
            det_hits=np.array(hits, dtype=np.int8),
            det_frames=np.array(det_frames, dtype=np.int32),
        )

    @staticmethod
    def _look_closer(detector: Any, gray: np.ndarray, box: np.ndarray) -> np.ndarray | None:
        """The followed face's box from the detector upsampled on the region around ``box``
        (it misses some faces on the whole frame that it finds larger), or None."""
        size = box[2:] - box[:2]
        lo = np.maximum(np.floor(box[:2] - CLOSER_LOOK_MARGIN * size), 0).astype(int)
        hi = np.minimum(np.ceil(box[2:] + CLOSER_LOOK_MARGIN * size), gray.shape[::-1]).astype(int)
        crop = np.ascontiguousarray(gray[lo[1] : hi[1], lo[0] : hi[0]])
        if min(crop.shape) < 2:
            return None
        upsample = 0 if crop.shape[0] >= DETECT_FULL_BELOW else 1
        offset = np.concatenate([lo, lo]).astype(np.float64)
        boxes = [_box_array(r) + offset for r in detector(crop, upsample)]
        overlap = [_iou(b, box) for b in boxes]
        if not overlap or max(overlap) < SAME_FACE_IOU:
            return None
        return boxes[int(np.argmax(overlap))]

    @staticmethod
    def _detect(detector: Any, gray: np.ndarray, box: np.ndarray | None) -> np.ndarray | None:
        """The box of the followed face (whose last box is ``box``) in this frame, or of the
        largest face when none is followed; None when the detector does not find it."""
        height = gray.shape[0]
        scale = 1.0
        image = gray
        if height >= DETECT_FULL_BELOW:
            from PIL import Image

            scale = DETECT_HEIGHT / height
            size = (int(round(gray.shape[1] * scale)), DETECT_HEIGHT)
            image = np.asarray(Image.fromarray(gray).resize(size, Image.Resampling.BILINEAR))
        boxes = [_box_array(r) / scale for r in detector(image, 0)]
        if not boxes:
            return None
        if box is None:
            return max(boxes, key=lambda b: (b[2] - b[0]) * (b[3] - b[1]))
        overlap = [_iou(b, box) for b in boxes]
        best = int(np.argmax(overlap))
        return boxes[best] if overlap[best] >= SAME_FACE_IOU else None
