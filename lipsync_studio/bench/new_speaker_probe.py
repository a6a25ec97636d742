"""The window's worst event-loop stall while File > New speaker tracks and trains videos and the
new model loads (``lipsync bench --gui``: ``new_speaker_stall_ms``).

Run as ``python -m lipsync_studio.bench.new_speaker_probe VIDEO... [--model M]`` (``bench.gui``
starts it in a child process with a display of its own): prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from lipsync_studio.bench.stall_probe import StallProbe, delete_now, probe_window, run_until
from lipsync_studio.config import TrainConfig

PROBE_CONFIG = TrainConfig(mixtures=4, aux_mixtures=4, history=3, histories=(3,), max_iter=10)
"""What the probe trains with: small, as the stall and not the model is measured (the work is
in the child process either way)."""


def measure_flow(
    videos: list[Path], *, model: str | None = None, cap_seconds: float = 600.0
) -> dict[str, Any]:
    """The window's worst event-loop stall from Track and train to the new model loaded.

    Returns
    -------
    dict with ``new_speaker_stall_ms`` (the figure kept under 50 ms: the worst of
    ``new_speaker_work_stall_ms``, from Track and train to the table, and
    ``new_speaker_load_stall_ms``, the model loading), ``new_speaker_seconds``,
    ``new_speaker_videos``, ``new_speaker_ok`` and, when it failed, ``new_speaker_note``
    """

    from lipsync_studio.ui.app import application

    app = application()
    with tempfile.TemporaryDirectory() as tmp:
        window = probe_window(model, Path(tmp))
        window.show()
        run_until(app, lambda: window.worker.warm_ups_done > 0, 120)
        controller, state = window.new_speaker, window.state
        controller.train_config, window.folders.data = PROBE_CONFIG, Path(tmp) / "data"
        dialog = controller.open_dialog()
        dialog.add_paths(list(videos))
        dialog.name.setText("bench")
        run_until(app, lambda: False, 0.5)
        probe = StallProbe()
        probe.start()
        start = time.perf_counter()
        dialog.start_button.click()
        run_until(app, lambda: controller.worker is None, cap_seconds)
        work_ms = probe.stop()
        # Loading the model it made is timed on its own: that is the window's own loading path.
        probe.start()
        made = controller.result is not None and run_until(
            app, lambda: state.pipeline is not None and "bench" in state.pipeline.model_path, 120
        )
        run_until(app, lambda: False, 1.0)
        load_ms = probe.stop()
        out: dict[str, Any] = {
            "new_speaker_seconds": round(time.perf_counter() - start, 2),
            "new_speaker_stall_ms": round(max(work_ms, load_ms), 1),
            "new_speaker_work_stall_ms": round(work_ms, 1),
            "new_speaker_load_stall_ms": round(load_ms, 1),
            "new_speaker_videos": len(videos),
            "new_speaker_ok": bool(made and controller.result is not None),
        }
        if not out["new_speaker_ok"]:
            controller.shutdown()
            errors = window.feedback.errors
            out["new_speaker_note"] = errors[-1] if errors else f"not done in {cap_seconds:.0f} s"
        window.close()
        delete_now(app, window)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lipsync_studio.bench.new_speaker_probe")
    p.add_argument("videos", nargs="+", type=Path, help="videos of one speaker")
    p.add_argument("--model", help="the model the window opens first")
    args = p.parse_args(argv)
    print(json.dumps(measure_flow(list(args.videos), model=args.model)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
