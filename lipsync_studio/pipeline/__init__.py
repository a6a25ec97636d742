"""The pipeline shared by the CLI, the GUI and the tests."""

from lipsync_studio.pipeline.pipeline import Conversion, Pipeline, StreamingSession

__all__ = ["Conversion", "Pipeline", "StreamingSession"]
