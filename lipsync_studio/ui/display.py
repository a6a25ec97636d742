"""The head view follows the state: the loaded head, the frame at the playhead of each shown
method, new results and layouts on their own pacer tick, and the live frame while recording."""

from __future__ import annotations

from PySide6.QtCore import QObject, Signal

from lipsync_studio.pipeline.compare import ClipResult
from lipsync_studio.ui.head_view import HeadView
from lipsync_studio.ui.microphone import RECORDING
from lipsync_studio.ui.pacing import RedrawPacer
from lipsync_studio.ui.state import AppState


class HeadDisplay(QObject):
    """Shows the state on the head view.

    New results or layouts redraw the head on its own pacer tick, after the plots, in two steps
    (the meshes blended on one tick, drawn on the next); the playhead (the audio clock) redraws
    it at once. While a take records, the head shows its live frames instead.

    Signals
    -------
    resultsDrawn() : the head view drew a frame of the newest results (a conversion or a
        re-solve); the app's --screenshot waits for it
    """

    resultsDrawn = Signal()

    def __init__(
        self, state: AppState, view: HeadView, pacer: RedrawPacer, parent: QObject | None = None
    ) -> None:
        super().__init__(parent)
        self.state, self.view, self.pacer = state, view, pacer
        self._drawn: ClipResult | None = None
        state.pipelineChanged.connect(self._pipeline_changed)
        state.compareChanged.connect(lambda _: self.pacer.schedule("head", self._show_results))
        state.resultsChanged.connect(lambda: self.pacer.schedule("head", self._show_results))
        state.positionChanged.connect(lambda _: self._show_frame())
        state.liveFrame.connect(lambda weights: self.view.set_frame([weights], ["live"]))
        view.frameDrawn.connect(self._frame_drawn)

    @property
    def live(self) -> bool:
        """A take is recording: the head shows the live conversion."""
        return self.state.microphone.user is RECORDING

    def _pipeline_changed(self) -> None:
        pipeline = self.state.pipeline
        if pipeline is not None and pipeline.head is not None:
            self.view.set_head(pipeline.head)

    def _show_frame(self) -> bool:
        """Show the frame at the playhead; True when the head view will repaint for it."""
        if self.live:
            return False
        weights = self.state.frame_weights()
        return bool(weights) and self.view.set_frame(weights, self.state.shown_methods())

    def _show_results(self) -> None:
        """Blend the head's meshes for new results now and draw them at the next pacer tick."""
        if not self.live:
            self.view.prepare(self.state.frame_weights())
        self.pacer.schedule("head-draw", self._draw_results)

    def _draw_results(self) -> None:
        if not self._show_frame():
            # The head already shows this frame: the new results are on screen as they are.
            self._frame_drawn()

    def _frame_drawn(self) -> None:
        results = self.state.results
        if results is not None and results is not self._drawn:
            self._drawn = results
            self.resultsDrawn.emit()
