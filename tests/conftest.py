"""Shared fixtures: the seeded rng, the shared data folder, a small real-data model, the bundled
pipeline, the ICT-FaceKit head, the desktop (Xvfb and PulseAudio) that the GUI modules use, the
main window and the utterances the dialog tests open; the live-out tests' loopback receiver and
clip; the Blender add-on's zip, the add-on imported here and the conversion its bakes are checked
against; and the bad-input tests' CLI runner, clip and bundled model read once."""

from __future__ import annotations

import faulthandler
import os
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from shared_data import require_shared

if TYPE_CHECKING:
    import moderngl
    from bad_input_helpers import Run
    from live_out_helpers import OscReceiver

    from lipsync_studio.core.head import Head
    from lipsync_studio.core.model import AudioVisualModel
    from lipsync_studio.pipeline import Pipeline

_exit_status = pytest.StashKey[int]()
EXIT_GRACE_SECONDS = 120.0
"""How long the interpreter may take to exit after the run; longer is a hang (a thread left running)."""


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    session.config.stash[_exit_status] = int(exitstatus)


def pytest_unconfigure(config: pytest.Config) -> None:
    """Fail the run instead of hanging when a test leaves a thread that keeps the interpreter alive.

    A watchdog (daemon, so it dies with a clean exit) prints every thread's stack and ends the
    process with a failing status if it is still alive ``EXIT_GRACE_SECONDS`` after the run.
    """
    status = config.stash.get(_exit_status, 1) or 1

    def watchdog() -> None:
        threading.Event().wait(EXIT_GRACE_SECONDS)
        sys.stderr.write(
            f"\ntests: the interpreter has not exited {EXIT_GRACE_SECONDS:.0f} s after the run; "
            "a thread a test started is still running. Every thread's stack:\n"
        )
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        os._exit(status)

    threading.Thread(target=watchdog, name="tests-exit-watchdog", daemon=True).start()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def grid_utts() -> Path:
    return require_shared("grid_s1", "utts")


@pytest.fixture(scope="session")
def grid_names(grid_utts: Path) -> list[str]:
    """Utterance names in a fixed shuffled order (the same split in every test)."""
    names = sorted(p.stem for p in grid_utts.glob("*.npz"))
    np.random.default_rng(0).shuffle(names)
    return names


@pytest.fixture(scope="session")
def small_corpus(grid_utts: Path, grid_names: list[str]):
    from lipsync_studio.data.corpus import read_corpus

    return read_corpus(grid_utts, names=grid_names[:120])


@pytest.fixture(scope="session")
def small_model(small_corpus):
    """A model trained on 120 real utterances with few mixtures: enough to test behaviour."""
    from lipsync_studio.config import TrainConfig
    from lipsync_studio.core.training import train_model

    cfg = TrainConfig(mixtures=4, aux_mixtures=8, history=5, histories=(3, 5), max_iter=30, em_subsample=2)
    return train_model(small_corpus.utterances, small_corpus.kind, train_config=cfg)


@pytest.fixture(scope="module")
def default_pipeline() -> Pipeline:
    """The bundled model and head, loaded once a module as the app and ``lipsync convert`` load them."""
    from lipsync_studio.pipeline import Pipeline

    return Pipeline.load()


@pytest.fixture(scope="module")
def ict_head() -> Head:
    """ICT-FaceKit (26,719 vertices, 53 ARKit-named blendshapes) through the project's loader,
    once a module; fails saying where it looked when the shared data lacks it."""
    from lipsync_studio.data.heads import load_head

    require_shared("ict_facekit", "ict_facekit_expressions.npz")
    return load_head("ict")


@pytest.fixture(scope="session")
def desktop(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """X server, sound server and private user folders, set up before the QApplication exists:
    one Xvfb and one PulseAudio for every GUI module of the session (``usefixtures("desktop")``)."""
    from desktop_env import pulseaudio_null_sink, xvfb
    from PySide6.QtGui import QSurfaceFormat

    from lipsync_studio.ui.head_view import default_surface_format

    root = tmp_path_factory.mktemp("desktop")
    with xvfb(root) as display, pulseaudio_null_sink(root / "pulse") as pulse:
        env = {
            "DISPLAY": display,
            "QT_QPA_PLATFORM": "xcb",
            "PULSE_SERVER": pulse,
            "XDG_DATA_HOME": str(root / "data"),
            "XDG_CONFIG_HOME": str(root / "config"),
        }
        old = {k: os.environ.get(k) for k in env}
        os.environ.update(env)
        os.environ.pop("WAYLAND_DISPLAY", None)
        QSurfaceFormat.setDefaultFormat(default_surface_format())
        yield env
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture(scope="session")
def qapp_args(desktop: dict[str, str], pytestconfig: pytest.Config) -> list[str]:
    """pytest-qt's QApplication arguments (its own default), asking for the desktop first: the
    display, the sound server and the GL format are then in place before any QApplication is
    made, whichever fixture asks for ``qtbot`` first."""
    return [str(pytestconfig.getini("qt_qapp_name"))]


@pytest.fixture(scope="session")
def model_file(small_model, grid_utts: Path, grid_names: list[str], tmp_path_factory) -> Path:
    """The small real-data model (L in {3, 5}) saved with its corpus and training names."""
    from lipsync_studio.io.model_file import save_model

    small_model.meta["corpus"] = str(grid_utts)
    small_model.meta["train_utterances"] = grid_names[:120]
    return Path(save_model(small_model, tmp_path_factory.mktemp("model") / "small.npz"))


@pytest.fixture(scope="module")
def ctx() -> Iterator[moderngl.Context]:
    """An off-screen GL context (EGL on Mesa llvmpipe) for one test module."""
    from lipsync_studio.render import create_offscreen_context

    context = create_offscreen_context()
    yield context
    context.release()


@pytest.fixture
def make_window(desktop: dict[str, str], qtbot: Any, tmp_path: Path) -> Iterator[Callable[..., Any]]:
    """Main windows (``desktop_env.new_window``): ``make_window(model, folder=None)`` keeps the
    window's settings and L cache in ``folder`` (the first in ``tmp_path``, the next ones in
    ``tmp_path/window<k>``); every window made is closed and deleted at the end of the test."""
    import shiboken6
    from desktop_env import new_window

    made: list[Any] = []

    def make(model: Path, folder: Path | None = None, *, timeout_ms: int = 60000) -> Any:
        if folder is None:
            folder = tmp_path if not made else tmp_path / f"window{len(made)}"
        folder.mkdir(parents=True, exist_ok=True)
        made.append(new_window(qtbot, model, folder, timeout_ms=timeout_ms))
        return made[-1]

    yield make
    for w in made:
        if shiboken6.isValid(w):
            w.close()
            w.deleteLater()


@pytest.fixture
def window_model(model_file: Path) -> Path:
    """The model the ``window`` opens: the small real-data model (a module may override it)."""
    return model_file


@pytest.fixture
def window(make_window: Callable[..., Any], window_model: Path) -> Any:
    """The main window on ``window_model``, its settings and L cache in ``tmp_path``, shown and
    loaded (the one window fixture of the GUI tests)."""
    return make_window(window_model)


@pytest.fixture(scope="session")
def utterances(grid_utts: Path, grid_names: list[str]) -> list[Path]:
    """Three corpus utterances the small model did not train on."""
    paths = [grid_utts / f"{name}.wav" for name in grid_names[200:203]]
    assert all(p.is_file() for p in paths)
    return paths


@pytest.fixture
def osc() -> Iterator[OscReceiver]:
    """A python-osc server on a loopback port for the live-out tests, closed after the test."""
    from live_out_helpers import OscReceiver

    receiver = OscReceiver()
    yield receiver
    receiver.close()


@pytest.fixture(scope="session")
def short_speech(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first 1.5 s of the live-out tests' utterance (silence, then speech) at 16 kHz."""
    import soundfile as sf
    from live_out_helpers import RATE, UTTERANCE

    from lipsync_studio.io.audio import load_audio

    speech = require_shared("grid_s1", "utts", f"{UTTERANCE}.wav")
    path = tmp_path_factory.mktemp("speech") / "short.wav"
    sf.write(str(path), load_audio(speech, RATE).samples[: int(1.5 * RATE)], RATE, subtype="PCM_16")
    return path


@pytest.fixture(scope="session")
def addon_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The Blender add-on as `lipsync blender-addon` writes it, once a session."""
    from lipsync_studio.cli import main as lipsync

    path = tmp_path_factory.mktemp("addon") / "lipsync_studio_blender.zip"
    assert lipsync(["blender-addon", "-o", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def addon(addon_zip: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """The add-on package, unzipped and imported in this (non-Blender) Python: its plain parts."""
    import zipfile

    from lipsync_studio.commands.blender_addon import ADDON_PACKAGE

    folder = tmp_path_factory.mktemp("unzipped")
    with zipfile.ZipFile(addon_zip) as z:
        z.extractall(folder)
    sys.path.insert(0, str(folder))
    import lipsync_studio_blender
    import lipsync_studio_blender.channels
    import lipsync_studio_blender.command
    import lipsync_studio_blender.osc
    import lipsync_studio_blender.product
    import lipsync_studio_blender.vmc

    assert Path(lipsync_studio_blender.__file__).parent.parent == folder
    yield lipsync_studio_blender
    sys.path.remove(str(folder))
    for name in [m for m in sys.modules if m.split(".")[0] == ADDON_PACKAGE]:
        del sys.modules[name]


@pytest.fixture(scope="session")
def first_reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path, Path]:
    """`lipsync convert` of a GRID utterance at the scene's rate with the default options, and
    the default head with its animation as GLB: (track, GLB, audio), for the add-on's bakes onto
    the default head and its live mode."""
    from blender_helpers import FPS, convert

    folder = tmp_path_factory.mktemp("first")
    utt = require_shared("grid_s1", "utts", "bbaf2n.wav")
    track = convert(utt, folder / "a.json", "--fps", str(FPS), "--gltf", str(folder / "default.glb"))
    return track, folder / "default.glb", utt


@pytest.fixture
def cli(capfd: pytest.CaptureFixture[str]) -> Callable[..., Run]:
    """Run the CLI in-process; capfd (not capsys) so that C libraries writing to fd 2 count too."""
    from bad_input_helpers import Run

    from lipsync_studio.cli import main

    def run(*args: object) -> Run:
        capfd.readouterr()
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse exits on its own after printing its one line
            code = int(exc.code or 0)
        out, err = capfd.readouterr()
        return Run(code, out, err)

    return run


@pytest.fixture
def short_wav(tmp_path: Path, grid_utts: Path) -> Path:
    """0.3 s of real speech (``bad_input_helpers.clip_speech``), 16-bit mono WAV."""
    import soundfile as sf
    from bad_input_helpers import clip_speech

    y, sr = clip_speech(grid_utts)
    path = tmp_path / "short.wav"
    sf.write(path, y[int(0.2 * sr) : int(0.5 * sr)], sr, subtype="PCM_16")
    return path


@pytest.fixture(scope="session")
def bundled_model_cache() -> dict[Path, AudioVisualModel]:
    """The bundled model as ``bundled_model_read_once`` reads it: once a session."""
    return {}


@pytest.fixture(scope="module")
def bundled_model_read_once(bundled_model_cache: dict[Path, AudioVisualModel]) -> Iterator[None]:
    """Read the bundled model once for the bad-input modules (``usefixtures``): ~150 conversions
    would otherwise spend most of their time re-reading the same unchanged file. Every other
    model file, good or bad, still goes through the real ``load_model``."""
    import lipsync_studio.io.model_file as model_file
    from lipsync_studio.resources import default_model_path

    real = model_file.load_model
    bundled = default_model_path().resolve()

    def load(path: str | Path) -> AudioVisualModel:
        if Path(path).resolve() != bundled:
            return real(path)
        if bundled not in bundled_model_cache:
            bundled_model_cache[bundled] = real(path)
        return bundled_model_cache[bundled]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(model_file, "load_model", load)
        yield
