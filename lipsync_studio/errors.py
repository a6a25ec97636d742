"""One exception tree for everything a person can act on.

Each message says what was wrong, with which file or value, and what to do about it.
The CLI turns any ``LipsyncError`` into one line on stderr and exit code 2.
"""

from __future__ import annotations


class LipsyncError(Exception):
    """Base of every error the project raises on purpose."""


class ParameterError(LipsyncError, ValueError):
    """A parameter is out of range or of the wrong kind."""


class AudioFileError(LipsyncError):
    """An audio file is missing, unreadable, empty or holds non-finite samples."""


class CorpusError(LipsyncError):
    """A training or evaluation corpus is malformed (missing partner files, shapes, fps)."""


class ModelFileError(LipsyncError):
    """A model file is corrupt, truncated, of another format version, or unsafe to load."""


class HeadError(LipsyncError):
    """A head (mesh, blendshapes, landmark vertices) is inconsistent or unreadable."""


class AudioDeviceError(LipsyncError):
    """An audio device is missing, busy, or failed while streaming."""


class ExportError(LipsyncError):
    """An export could not be written (bad track, unwritable folder, full disk), or a weight
    file (a JSON track, a Live Link Face CSV) could not be read."""


class RenderError(LipsyncError):
    """No OpenGL context could be made, or drawing failed."""


class VideoFileError(LipsyncError):
    """A video is missing, unreadable, truncated, has no frames or no audio track."""


class TrackingError(LipsyncError):
    """Face tracking cannot run (the tracking extra is missing) or found no face at all."""


class Cancelled(LipsyncError):
    """The user stopped a long job; whatever it had made is gone."""


class RetrainCancelled(Cancelled):
    """Training of a principal GMM was cancelled by the user."""


class SpeakerCancelled(Cancelled):
    """Making a new speaker was cancelled by the user."""


class AdaptCancelled(Cancelled):
    """Adapting the model to a speaker's video was cancelled by the user."""


def error_class(name: str) -> type[LipsyncError]:
    """The class of this tree called ``name`` (as a child process reports it), else LipsyncError."""
    found = globals().get(name)
    if isinstance(found, type) and issubclass(found, LipsyncError):
        return found
    return LipsyncError
