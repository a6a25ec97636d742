"""`lipsync-studio [AUDIO] [--model M] [--head H] [--voice V] [--compare | --no-compare] [--at SECONDS]
[--size WxH] [--screenshot PNG] [--quit-after SECONDS]`.

A flag wins over what the app remembers from the last run (Compare, the window's size): the
remembered settings are applied when the window is made, the flags after.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from lipsync_studio.ui.main_window import MainWindow

logger = logging.getLogger(__name__)

NO_DISPLAY = (
    "lipsync-studio: no display (neither DISPLAY nor WAYLAND_DISPLAY is set); run it in a desktop "
    "session or under `xvfb-run -a lipsync-studio`, or use `lipsync convert` and `lipsync render` "
    "without a window"
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="lipsync-studio", description="Speech-driven facial animation, live.")
    p.add_argument("audio", nargs="?", help="audio file to open (default: the bundled demo)")
    p.add_argument("--model", help="model file (.npz; default: the bundled model)")
    p.add_argument("--head", help="head: default, ict, an .npz, a glTF or a folder of OBJ files")
    p.add_argument(
        "--voice", metavar="VOICE", help="a voice calibration for the model (from `lipsync adapt`)"
    )
    p.add_argument(
        "--compare",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="start with conventional | proposed side by side, or not (default: as last time)",
    )
    p.add_argument(
        "--screenshot", metavar="PNG", help="save the whole window once the first conversion is drawn"
    )
    p.add_argument(
        "--quit-after", metavar="SECONDS", type=float, help="close cleanly after this many seconds"
    )
    p.add_argument("--at", metavar="SECONDS", type=float, default=0.0, help="put the playhead here at start")
    p.add_argument(
        "--size", metavar="WxH", default="", help="window size, e.g. 1600x1000 (default: as last time)"
    )
    return p.parse_args(argv)


def has_display() -> bool:
    """A display server to connect to (always true on Windows and macOS)."""
    if not sys.platform.startswith("linux"):
        return True
    if os.environ.get("QT_QPA_PLATFORM", "").startswith(("offscreen", "minimal")):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def application() -> QApplication:
    """The process's QApplication, made once with the head view's GL format.

    Qt waits 5 ms by default before it paints a widget that asked for a repaint; with the live
    head that is 5 ms more between a frame and its pixels, so repaints start at once.
    """
    from PySide6.QtGui import QSurfaceFormat
    from PySide6.QtWidgets import QApplication

    from lipsync_studio.ui.head_view import default_surface_format

    os.environ.setdefault("QT_QPA_UPDATE_IDLE_TIME", "0")
    QSurfaceFormat.setDefaultFormat(default_surface_format())
    app = QApplication.instance()
    return app if isinstance(app, QApplication) else QApplication(sys.argv[:1])


def open_window(args: argparse.Namespace, settings: QSettings | None = None) -> MainWindow:
    """The main window for ``args`` (from ``parse_args``), with ``settings`` (the user's by
    default) applied first and the flags after, so that a flag wins over a remembered setting."""
    from lipsync_studio.ui.main_window import MainWindow

    window = MainWindow(model=args.model, head=args.head, settings=settings)
    if args.size:
        try:
            w, h = (int(v) for v in args.size.lower().split("x"))
            window.resize(w, h)
        except ValueError:
            window.feedback.error(f"--size must look like 1600x1000, got {args.size!r}")
    elif not window.settings.geometry()[0]:
        window.resize(1500, 950)
    if args.compare is not None:
        window.state.set_compare(args.compare)
    return window


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if not has_display():
        print(NO_DISPLAY, file=sys.stderr)
        return 2
    if args.quit_after is not None and args.quit_after <= 0:
        print("lipsync-studio: --quit-after must be positive", file=sys.stderr)
        return 2
    from PySide6.QtCore import QTimer

    from lipsync_studio.resources import demo_audio_path
    from lipsync_studio.ui.logging_setup import install_error_hooks, setup_logging

    log_path = setup_logging()
    install_error_hooks()
    app = application()
    app.setApplicationName("Lipsync Studio")
    app.setOrganizationName("lipsync-studio")
    window = open_window(args)
    window.show()
    audio = args.audio or str(demo_audio_path())
    window.loading.open_audio(audio)
    if args.at > 0:
        window.state.set_position(args.at)
    logger.info("lipsync-studio started; log file %s", log_path)
    status = {"code": 0}
    # With --voice, the screenshot waits for the calibrated conversion (or the voice's refusal).
    waiting = {"voice": bool(args.voice), "saving": False}
    state = window.state
    if args.voice:

        def load_voice() -> None:
            state.pipelineChanged.disconnect(load_voice)
            window.voice.load(args.voice)

        state.pipelineChanged.connect(load_voice)
        state.calibrationChanged.connect(lambda _: waiting.update(voice=False))
    if args.screenshot:
        target = Path(args.screenshot)

        def save() -> None:
            image = window.grab_window()
            target.parent.mkdir(parents=True, exist_ok=True)
            if not image.save(str(target)):
                window.feedback.error(f"{target}: could not write the screenshot")
                status["code"] = 1
            else:
                logger.info("saved screenshot %s", target)

        def save_soon() -> None:
            if waiting["voice"] or waiting["saving"]:
                return
            waiting["saving"] = True
            # Let the plots and labels finish their own repaint before grabbing the window.
            QTimer.singleShot(300, save)

        def voice_refused(_text: str) -> None:
            waiting["voice"] = False
            if state.results is not None:
                save_soon()

        window.display.resultsDrawn.connect(save_soon)
        window.voice.failed.connect(voice_refused)
    if args.quit_after is not None:
        QTimer.singleShot(int(args.quit_after * 1000), window.close)
    app.exec()
    window.shutdown()
    return status["code"]


if __name__ == "__main__":
    sys.exit(main())
