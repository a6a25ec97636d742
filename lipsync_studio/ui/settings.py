"""What the app remembers between runs, in QSettings: layout, recent files, devices, parameters."""

from __future__ import annotations

from typing import Any

from PySide6.QtCore import QByteArray, QSettings

from lipsync_studio.errors import ParameterError
from lipsync_studio.pipeline.live import BLOCK_MS_CHOICES
from lipsync_studio.ui.state import AppState

MAX_RECENT = 10


class Settings:
    """A thin typed layer over ``QSettings``.

    Parameters
    ----------
    settings : the QSettings to use; the user's own (organisation "lipsync-studio") by default.
        Tests pass an INI file in a temporary folder.
    """

    def __init__(self, settings: QSettings | None = None) -> None:
        self.q = settings if settings is not None else QSettings("lipsync-studio", "Lipsync Studio")

    # -- window layout -------------------------------------------------------------------------
    def geometry(self) -> tuple[QByteArray | None, QByteArray | None]:
        g, s = self.q.value("window/geometry"), self.q.value("window/state")
        return (g if isinstance(g, QByteArray) else None, s if isinstance(s, QByteArray) else None)

    def save_geometry(self, geometry: QByteArray, state: QByteArray) -> None:
        self.q.setValue("window/geometry", geometry)
        self.q.setValue("window/state", state)

    # -- recent files --------------------------------------------------------------------------
    def recent_files(self) -> list[str]:
        value: Any = self.q.value("files/recent", [])
        if isinstance(value, str):
            value = [value]
        return [str(v) for v in (value or [])][:MAX_RECENT]

    def add_recent(self, path: str) -> list[str]:
        files = [path] + [p for p in self.recent_files() if p != path]
        self.q.setValue("files/recent", files[:MAX_RECENT])
        return files[:MAX_RECENT]

    # -- devices and parameters ----------------------------------------------------------------
    def devices(self) -> tuple[str, str]:
        return str(self.q.value("audio/output", "") or ""), str(self.q.value("audio/input", "") or "")

    def save_devices(self, output: str, input_: str) -> None:
        self.q.setValue("audio/output", output)
        self.q.setValue("audio/input", input_)

    def block_ms(self, default: int) -> int:
        """The live input block in ms, ``default`` when none is saved or it is not a number."""
        value: Any = self.q.value("audio/block_ms", default)
        try:
            return int(value)
        except (TypeError, ValueError):
            return default

    def save_block_ms(self, block_ms: int) -> None:
        """Remember the live block now (it is chosen rarely, and kept if the app dies)."""
        self.q.setValue("audio/block_ms", int(block_ms))
        self.q.sync()

    def save_parameters(self, state: AppState) -> None:
        """Remember the state's parameters, the devices chosen and the live block."""
        s = state.solver
        for key, value in (
            ("method", state.method),
            ("history", state.history or 0),
            ("articulation", state.convert_config.articulation),
            ("beta", s.beta),
            ("r", s.r),
            ("max_iter", s.max_iter),
            ("solver", s.solver),
            ("shapes", s.shapes),
            ("compare", int(state.compare)),
            ("loop", int(state.loop)),
        ):
            self.q.setValue(f"parameters/{key}", value)
        self.save_devices(state.output_device, state.input_device)
        self.save_block_ms(state.block_ms)
        self.q.sync()

    def restore_parameters(self, state: AppState) -> list[str]:
        """Apply the saved parameters that need no model (solver, articulation, Compare, Loop, the
        live block) to ``state``, when the window is made: the command line's flags are applied
        after, and win. Returns messages for values that were refused."""
        refused: list[str] = []
        q: Any = self.q
        block = self.block_ms(state.block_ms)
        if block in BLOCK_MS_CHOICES:
            state.set_block_ms(block)
        if not q.contains("parameters/beta"):
            return refused
        try:
            state.set_solver(
                beta=float(q.value("parameters/beta")),
                r=float(q.value("parameters/r")),
                max_iter=int(q.value("parameters/max_iter")),
                solver=str(q.value("parameters/solver")),
                shapes=str(q.value("parameters/shapes", "all") or "all"),
            )
        except (ParameterError, TypeError, ValueError) as exc:
            refused.append(f"saved solver settings ignored: {exc}")
        try:
            state.set_articulation(float(q.value("parameters/articulation", 0.0) or 0.0))
        except (ParameterError, TypeError, ValueError) as exc:
            refused.append(f"saved articulation ignored: {exc}")
        state.set_compare(bool(int(q.value("parameters/compare", 0) or 0)))
        state.set_loop(bool(int(q.value("parameters/loop", 0) or 0)))
        return refused

    def restore_model_choices(self, state: AppState) -> list[str]:
        """Apply the saved method and L, which the model must offer, once the first model is
        loaded; returns messages for values that were refused."""
        refused: list[str] = []
        q: Any = self.q
        method = str(q.value("parameters/method", "") or "")
        try:
            if method:
                state.set_method(method)
        except ParameterError as exc:
            refused.append(f"saved method ignored: {exc}")
        history = int(q.value("parameters/history", 0) or 0)
        if history in state.histories:
            state.set_history(history)
        return refused
