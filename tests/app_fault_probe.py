"""Drive the real main window through a sound-device fault in a process of its own.

PortAudio lists the devices once per process, so a machine with no sound device at all, or a
sound server killed mid-recording, is staged in a child; ``tests/test_device_faults.py`` runs
this script and checks the JSON it prints last.

    python tests/app_fault_probe.py no-device AUDIO OUT_DIR
    python tests/app_fault_probe.py device-lost AUDIO OUT_DIR PULSE_PID
    python tests/app_fault_probe.py crash AUDIO OUT_DIR    (records, then kills itself)
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any


def main(argv: list[str]) -> int:
    scenario, audio, out_dir = argv[0], Path(argv[1]), Path(argv[2])
    from PySide6.QtCore import QSettings
    from PySide6.QtGui import QSurfaceFormat
    from PySide6.QtWidgets import QApplication

    from lipsync_studio.bench.stall_probe import run_until as wait
    from lipsync_studio.io.audio_device import list_devices
    from lipsync_studio.ui.head_view import default_surface_format
    from lipsync_studio.ui.main_window import MainWindow

    QSurfaceFormat.setDefaultFormat(default_surface_format())
    app = QApplication(sys.argv[:1])
    settings = QSettings(str(out_dir / "settings.ini"), QSettings.Format.IniFormat)
    window = MainWindow(settings=settings, retrain_options={"cache_dir": out_dir / "cache"})
    window.resize(1200, 800)
    window.show()
    drawn: list[bool] = []
    window.display.resultsDrawn.connect(lambda: drawn.append(True))
    window.loading.open_audio(audio)
    report: dict[str, Any] = {"converted": wait(app, lambda: bool(drawn), 120)}
    c = window.controls
    report["play_enabled"] = c.playback.play_button.isEnabled()
    report["record_enabled"] = c.recording.record_button.isEnabled()
    report["record_tooltip"] = c.recording.record_button.toolTip()
    report["record_note"] = c.recording.latency.text()
    report["status"] = window.statusBar().currentMessage()

    if scenario == "no-device":
        report["devices"] = [d.label for d in list_devices()]
        report["play_started"] = window.playback.play()
        report["record_started"] = window.recording.start(out_dir / "never.wav")
        written = window.exporter.export(json=out_dir / "clip.json", fps=30.0)
        report["exported"] = [str(p) for p in written]
        window.playback.refresh_devices(rescan=True)
        report["record_enabled_after_rescan"] = c.recording.record_button.isEnabled()
    elif scenario == "device-lost":
        pulse_pid = int(argv[3])
        target = out_dir / "lost.wav"
        report["record_started"] = window.recording.start(target)
        recorder = window.recording.recorder
        wait(app, lambda: recorder is not None and recorder.frames_written > 16000, 30)
        report["frames_before_kill"] = recorder.frames_written if recorder is not None else 0
        drawn_before = len(drawn)
        os.kill(pulse_pid, signal.SIGKILL)
        start = time.monotonic()
        report["stopped_by_itself"] = wait(app, lambda: window.recording.recorder is None, 15)
        report["seconds_to_notice"] = round(time.monotonic() - start, 2)
        stats = window.recording.last_recording
        report["recording_path"] = str(stats.path) if stats is not None else None
        report["recording_frames"] = stats.frames if stats is not None else None
        report["opened"] = window.state.audio_path
        report["reconverted"] = wait(app, lambda: len(drawn) > drawn_before, 60)
    elif scenario == "crash":
        target = out_dir / "crash.wav"
        report["record_started"] = window.recording.start(target)
        recorder = window.recording.recorder
        wait(app, lambda: recorder is not None and recorder.frames_written > 16000, 30)
        frames = recorder.frames_written if recorder is not None else 0
        print(json.dumps({"frames_before_crash": frames, "path": str(target)}), flush=True)
        os.kill(os.getpid(), signal.SIGKILL)  # no clean-up of any kind: as a crash
    else:
        raise SystemExit(f"unknown scenario {scenario!r}")
    report["errors"] = list(window.feedback.errors)
    window.close()
    window.deleteLater()
    app.processEvents()
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
