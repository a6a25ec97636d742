"""The delivered forms of the app: the PyInstaller one-folder build and `pip install .` into a new venv.

Each test runs the delivered executables as a user would, in their own processes, under a private
Xvfb and PulseAudio (tests/desktop_env.py), and compares what they write with what the checkout's
own code writes for the same input. Slow (the build takes about two minutes, the fresh install about
as long), but it runs in CI.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from desktop_env import pulseaudio_null_sink, xvfb
from PIL import Image

from lipsync_studio import __version__
from lipsync_studio.resources import demo_audio_path

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parent.parent
# The test's own build lives under the repo's build/ (ignored by git) and leaves a developer's
# dist/ alone; build_app.sh builds into <repo>/dist by default.
BUILD_ROOT = REPO / "build" / "packaging-test"
WINDOW = (1500, 950)
# A minute of slack over --quit-after for start-up on a loaded machine.
GUI_TIMEOUT = 120
# The GUI converts the first seconds of the demo: the whole 13 s clip takes 7-9 s to convert on
# llvmpipe with 2 cores, too close to the 15 s --quit-after once the machine is busy.
GUI_CLIP_SECONDS = 6.0


def clean_env(**extra: str) -> dict[str, str]:
    """The environment for a delivered executable: nothing pointing back into this venv or checkout."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in {"VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "WAYLAND_DISPLAY"}
    }
    env.update(extra)
    return env


def run(
    cmd: list[str | Path], *, cwd: Path, env: dict[str, str], timeout: float
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )


def must(proc: subprocess.CompletedProcess[str], what: str) -> subprocess.CompletedProcess[str]:
    """Fail with the command's output when it did not exit 0."""
    if proc.returncode != 0:
        pytest.fail(
            f"{what} exited {proc.returncode}\n--- stdout\n{proc.stdout[-3000:]}"
            f"\n--- stderr\n{proc.stderr[-5000:]}",
            pytrace=False,
        )
    return proc


@pytest.fixture(scope="module")
def desktop(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """DISPLAY and PULSE_SERVER of a private X and sound server, for child processes only."""
    root = tmp_path_factory.mktemp("desktop")
    with xvfb(root) as display, pulseaudio_null_sink(root / "pulse") as pulse:
        yield {"DISPLAY": display, "QT_QPA_PLATFORM": "xcb", "PULSE_SERVER": pulse}


@pytest.fixture(scope="module")
def built_app() -> Path:
    """Run packaging/build_app.sh; the folder holding both executables."""
    dist = BUILD_ROOT / "dist"
    proc = run(
        ["bash", REPO / "packaging" / "build_app.sh"],
        cwd=REPO,
        env=clean_env(
            LIPSYNC_VENV=str(Path(sys.executable).parent.parent),
            LIPSYNC_DIST=str(dist),
            LIPSYNC_BUILD=str(BUILD_ROOT / "work"),
        ),
        timeout=1800,
    )
    must(proc, "packaging/build_app.sh")
    app = dist / "lipsync-studio"
    for name in ("lipsync-studio", "lipsync", "lipsync-studio.desktop", "lipsync-studio.png"):
        assert (app / name).is_file(), f"the build has no {name} in {app}"
    return app


@pytest.fixture(scope="module")
def reference_track(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """`lipsync convert` of the demo audio by the checkout's own code (the answer to compare with)."""
    out = tmp_path_factory.mktemp("reference") / "demo.json"
    must(
        run(
            [sys.executable, "-m", "lipsync_studio.cli", "convert", demo_audio_path(), "-o", out],
            cwd=REPO,
            env=dict(os.environ),
            timeout=300,
        ),
        "the checkout's lipsync convert",
    )
    return json.loads(out.read_text())


def assert_screenshot_shows_the_app(png: Path) -> None:
    """The PNG is the whole window with the head drawn, not a black, grey or empty grab."""
    assert png.is_file(), f"no screenshot at {png}"
    image = np.asarray(Image.open(png).convert("RGB")).astype(np.int32)
    assert image.shape[:2] == (WINDOW[1], WINDOW[0]), f"screenshot is {image.shape[1]}x{image.shape[0]}"
    colours = np.unique(image.reshape(-1, 3) @ np.array([1 << 16, 1 << 8, 1])).size
    assert colours > 2000, f"only {colours} distinct colours: the window is blank"
    assert image.std() > 20, "the screenshot has almost no contrast"
    # The head view fills the upper left; the bundled head's skin is the only large warm area in the
    # window (the background is a blue-grey gradient, the plots are dark). A failed GL context leaves
    # that area black or the clear colour.
    view = image[: WINDOW[1] // 2, : WINDOW[0] * 2 // 3]
    r, g, b = view[..., 0], view[..., 1], view[..., 2]
    skin = (r > 120) & (r > g + 15) & (g > b + 5)
    assert skin.mean() > 0.05, f"the head view shows no head (skin pixels {skin.mean():.1%})"


@pytest.fixture(scope="module")
def gui_clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first ``GUI_CLIP_SECONDS`` of the bundled demo, as 16-bit WAV."""
    import soundfile as sf

    audio, rate = sf.read(demo_audio_path(), dtype="int16")
    path = tmp_path_factory.mktemp("clip") / "demo_start.wav"
    sf.write(path, audio[: int(GUI_CLIP_SECONDS * rate)], rate, subtype="PCM_16")
    return path


def launch_gui(executable: Path, audio: Path, desktop: dict[str, str], home: Path) -> Path:
    """Open ``audio`` in the GUI with --screenshot and --quit-after 15; returns the PNG it wrote."""
    png = home / "screenshot.png"
    env = clean_env(
        **desktop,
        HOME=str(home),
        XDG_DATA_HOME=str(home / "data"),
        XDG_CONFIG_HOME=str(home / "config"),
        XDG_CACHE_HOME=str(home / "cache"),
    )
    proc = run(
        [
            executable,
            audio,
            "--screenshot",
            png,
            "--quit-after",
            "15",
            "--size",
            f"{WINDOW[0]}x{WINDOW[1]}",
            "--at",
            "3.0",
        ],
        cwd=home,
        env=env,
        timeout=GUI_TIMEOUT,
    )
    log = home / "data" / "lipsync-studio" / "logs" / "lipsync-studio.log"
    log_text = log.read_text(errors="replace") if log.is_file() else "(no log file)"
    if proc.returncode != 0:
        pytest.fail(
            f"{executable.name} exited {proc.returncode}\n--- stderr\n{proc.stderr[-4000:]}"
            f"\n--- log\n{log_text[-4000:]}",
            pytrace=False,
        )
    assert "Traceback" not in proc.stderr, proc.stderr[-4000:]
    assert " ERROR " not in log_text, log_text[-4000:]
    assert "converted" in log_text, f"the app never converted the demo audio; its log:\n{log_text[-4000:]}"
    return png


def assert_addon_written_by(cli: Path, tmp_path: Path, env: dict[str, str]) -> None:
    """`lipsync blender-addon` of a delivered form zips the checkout's add-on source as it is and
    records that form's own `lipsync` as the command the add-on runs."""
    from lipsync_studio.commands.blender_addon import ADDON_PACKAGE, addon_files, addon_source

    out = tmp_path / "addon.zip"
    must(run([cli, "blender-addon", "-o", out], cwd=tmp_path, env=env, timeout=120), "lipsync blender-addon")
    root = addon_source()
    with zipfile.ZipFile(out) as z:
        for path in addon_files():
            name = f"{ADDON_PACKAGE}/{path.relative_to(root).as_posix()}"
            assert z.read(name) == path.read_bytes(), f"{name} differs from the checkout's"
        product = json.loads(z.read(f"{ADDON_PACKAGE}/product.json"))
    assert product["command"] == str(cli)


def assert_same_track(produced: Path, reference: dict, *, atol: float) -> None:
    track = json.loads(produced.read_text())
    assert track["names"] == reference["names"]
    assert track["fps"] == reference["fps"]
    got, want = np.asarray(track["weights"], dtype=float), np.asarray(reference["weights"], dtype=float)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=atol)


def test_built_gui_opens_converts_and_draws_the_head(
    built_app: Path, gui_clip: Path, desktop: dict[str, str], tmp_path: Path
) -> None:
    png = launch_gui(built_app / "lipsync-studio", gui_clip, desktop, tmp_path)
    assert_screenshot_shows_the_app(png)


def test_build_carries_a_desktop_entry_that_names_its_executable_and_icon(built_app: Path) -> None:
    import configparser

    entry = configparser.ConfigParser(interpolation=None)
    entry.optionxform = str  # type: ignore[assignment,method-assign]
    entry.read(built_app / "lipsync-studio.desktop", encoding="utf-8")
    desktop = entry["Desktop Entry"]
    assert desktop["Type"] == "Application"
    assert (built_app / desktop["Exec"].split()[0]).is_file()
    assert (built_app / desktop["TryExec"]).is_file()
    icon = Image.open(built_app / f"{desktop['Icon']}.png")
    # Freedesktop icon themes take square PNGs; 256 px is the largest size most launchers ask for.
    assert icon.size == (256, 256)
    assert icon.mode == "RGBA"
    pixels = np.asarray(icon)
    assert pixels[..., 3].min() == 0 and pixels[..., 3].max() == 255, "no rounded transparent corners"
    assert np.unique(pixels[..., :3].reshape(-1, 3), axis=0).shape[0] > 1000, "the icon is flat"


def test_built_cli_converts_renders_and_rejects_bad_audio(
    built_app: Path, reference_track: dict, tmp_path: Path
) -> None:
    cli = built_app / "lipsync"
    env = clean_env(HOME=str(tmp_path), XDG_DATA_HOME=str(tmp_path / "data"))
    version = must(run([cli, "--version"], cwd=tmp_path, env=env, timeout=60), "lipsync --version")
    assert version.stdout.strip() == f"lipsync-studio {__version__}"

    # The bundled demo inside the build, so the test also shows the assets were collected.
    demo = built_app / "_internal" / "lipsync_studio" / "assets" / "audio" / "demo.wav"
    assert demo.is_file(), "the build has no bundled demo audio"
    out = tmp_path / "demo.json"
    must(run([cli, "convert", demo, "-o", out], cwd=tmp_path, env=env, timeout=300), "lipsync convert")
    # Same code, same libraries, same bundled model: the same numbers.
    assert_same_track(out, reference_track, atol=1e-9)

    # Headless EGL and the bundled ffmpeg binary, both loaded at run time rather than imported.
    video = tmp_path / "demo.mp4"
    must(
        run(
            [cli, "render", demo, "-o", video, "--size", "320x240", "--fps", "10", "--samples", "0"],
            cwd=tmp_path,
            env=env,
            timeout=300,
        ),
        "lipsync render",
    )
    import imageio_ffmpeg

    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(video))
    duration = len(reference_track["weights"]) / reference_track["fps"]
    assert abs(seconds - duration) < 0.2
    assert abs(frames - duration * 10) <= 1

    # The frozen CLI keeps its one-line errors: text named .wav is exit 2, no traceback, no output.
    fake = tmp_path / "notes.wav"
    fake.write_text("this is not audio\n")
    bad = run([cli, "convert", fake, "-o", tmp_path / "bad.json"], cwd=tmp_path, env=env, timeout=120)
    assert bad.returncode == 2, bad.stderr
    assert "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert not (tmp_path / "bad.json").exists()

    assert_addon_written_by(cli, tmp_path, env)


def test_pip_install_into_a_fresh_venv_gives_both_commands(
    tmp_path: Path, gui_clip: Path, desktop: dict[str, str], reference_track: dict
) -> None:
    venv = tmp_path / "venv"
    # The project venv's base interpreter; the new venv sees none of the project venv's packages.
    base = getattr(sys, "_base_executable", sys.executable)
    must(run([base, "-m", "venv", venv], cwd=tmp_path, env=clean_env(), timeout=300), "python -m venv")
    env = clean_env(PIP_DISABLE_PIP_VERSION_CHECK="1", HOME=os.environ.get("HOME", str(tmp_path)))
    # A real install with all dependencies; pip's cache is reused when it has them.
    must(
        run([venv / "bin" / "python", "-m", "pip", "install", REPO], cwd=tmp_path, env=env, timeout=1800),
        "pip install .",
    )
    bin_dir = venv / "bin"
    user = clean_env(HOME=str(tmp_path), XDG_DATA_HOME=str(tmp_path / "data"))
    version = must(
        run([bin_dir / "lipsync", "--version"], cwd=tmp_path, env=user, timeout=60), "lipsync --version"
    )
    assert version.stdout.strip() == f"lipsync-studio {__version__}"

    where = must(
        run(
            [
                bin_dir / "python",
                "-c",
                "from lipsync_studio.resources import demo_audio_path as d; print(d())",
            ],
            cwd=tmp_path,
            env=user,
            timeout=60,
        ),
        "locating the installed assets",
    )
    demo = Path(where.stdout.strip())
    assert demo.is_file() and venv in demo.parents, f"assets not installed into the venv: {demo}"
    out = tmp_path / "demo.json"
    must(
        run([bin_dir / "lipsync", "convert", demo, "-o", out], cwd=tmp_path, env=user, timeout=300),
        "lipsync convert",
    )
    # pip may resolve other (newer) library versions than the project venv has.
    assert_same_track(out, reference_track, atol=1e-3)
    assert_addon_written_by(bin_dir / "lipsync", tmp_path, user)

    home = tmp_path / "gui"
    home.mkdir()
    png = launch_gui(bin_dir / "lipsync-studio", gui_clip, desktop, home)
    assert_screenshot_shows_the_app(png)
