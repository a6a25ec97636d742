"""The Blender add-on written by `lipsync blender-addon`: the zip, its plain-Python parts, and the
add-on running in Blender 5.0.1 (``bpy`` as a module, from ``packaging/install_readers.sh``).

In Blender (``readers/blender_addon_driver.py``): it installs and registers as a legacy add-on
and as an extension; bakes onto the default head imported from our own GLB and onto ICT-FaceKit
give, at every frame, the values of ``lipsync convert --fps <scene fps>`` run here with the same
options; a second bake replaces the first; each bake is one undo step; a file's audio becomes
a sound strip; keys in other casings and a name map; the refusals; an FBX exported by Blender
reads back with the same keys; live mode receives ``lipsync live --file`` while the test drains.
"""

from __future__ import annotations

import ast
import base64
import json
import math
import os
import socket
import subprocess
import sys
import threading
import tomllib
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from readers.runner import blender_dump, blender_python
from shared_data import require_shared

from lipsync_studio import __version__
from lipsync_studio.cli import main as lipsync
from lipsync_studio.commands.blender_addon import ADDON_PACKAGE, addon_files, addon_source
from lipsync_studio.config import EXPORT_FPS, METHODS, SOLVERS
from lipsync_studio.io.export.name_map import ARKIT_52, arkit_name
from lipsync_studio.resources import demo_audio_path

HERE = Path(__file__).resolve().parent
DRIVER = HERE / "readers" / "blender_addon_driver.py"
LIPSYNC = Path(sys.executable).with_name("lipsync")
TOLERANCE = 1e-4
"""Largest difference between a baked shape key and `lipsync convert`'s weight (both have 6
decimals or better: the JSON track's weights are written with 6)."""


# --- the zip ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def addon_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("addon") / "lipsync_studio_blender.zip"
    assert lipsync(["blender-addon", "-o", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def addon(addon_zip: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """The add-on package, unzipped and imported in this (non-Blender) Python: its plain parts."""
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


def test_zip_holds_one_package_with_its_manifest_bl_info_and_product_file(addon_zip: Path) -> None:
    with zipfile.ZipFile(addon_zip) as z:
        names = z.namelist()
        manifest = tomllib.loads(z.read(f"{ADDON_PACKAGE}/blender_manifest.toml").decode())
        init = z.read(f"{ADDON_PACKAGE}/__init__.py").decode()
        product = json.loads(z.read(f"{ADDON_PACKAGE}/product.json"))
    assert {n.split("/")[0] for n in names} == {ADDON_PACKAGE}
    root = addon_source()
    assert sorted(names) == sorted(
        [f"{ADDON_PACKAGE}/{p.relative_to(root).as_posix()}" for p in addon_files()]
        + [f"{ADDON_PACKAGE}/product.json"]
    )
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]

    assert manifest["id"] == ADDON_PACKAGE and manifest["type"] == "add-on"
    assert manifest["version"] == __version__
    assert manifest["blender_version_min"] == "4.2.0"
    # Blender reads bl_info without running the file (ast), so it must be a literal.
    info = next(
        ast.literal_eval(node.value)
        for node in ast.parse(init).body
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "bl_info"
    )
    assert info["version"] == tuple(int(p) for p in __version__.split("."))
    assert info["blender"] == (4, 2, 0)
    assert "register" in init and "unregister" in init

    assert product["version"] == __version__
    assert Path(product["command"]) == LIPSYNC, "the zip records this installation's command"
    assert product["methods"] == list(METHODS) and product["solvers"] == list(SOLVERS)
    assert product["frame_rates"] == list(EXPORT_FPS)
    assert product["arkit_names"] == list(ARKIT_52)


def test_the_addon_imports_only_the_standard_library_and_blender() -> None:
    allowed = set(sys.stdlib_module_names) | {"bpy", "bpy_extras", "addon_utils"}
    for path in addon_files():
        if path.suffix != ".py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                roots = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                roots = [] if node.level else [str(node.module).split(".")[0]]
            else:
                continue
            for name in roots:
                assert name in allowed, f"{path.name} imports {name}: Blender's Python lacks it"


def test_blender_addon_refuses_an_output_that_is_not_a_zip(tmp_path: Path, capsys) -> None:
    assert lipsync(["blender-addon", "-o", str(tmp_path / "addon.tar")]) == 2
    err = capsys.readouterr().err
    assert "give -o NAME.zip" in err and "Traceback" not in err
    assert not (tmp_path / "addon.tar").exists()


# --- the OSC decoder, against python-osc ------------------------------------------------------


def _plain(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def test_osc_decoder_reads_every_argument_type_python_osc_writes(addon) -> None:
    from pythonosc.osc_message import OscMessage
    from pythonosc.osc_message_builder import OscMessageBuilder as B

    b = B(address="/VMC/Ext/Blend/Val")
    for value, kind in [
        ("mouthSmileLeft", B.ARG_TYPE_STRING),
        ("", B.ARG_TYPE_STRING),
        ("ÄÖü☺", B.ARG_TYPE_STRING),
        (0.123456789, B.ARG_TYPE_FLOAT),
        (-1.5e-30, B.ARG_TYPE_FLOAT),
        (2.0**-1074, B.ARG_TYPE_DOUBLE),
        (-(2**31), B.ARG_TYPE_INT),
        (2**62 + 3, B.ARG_TYPE_INT64),
        (b"\x00\x01\x02", B.ARG_TYPE_BLOB),
        (0xFF8000C0, B.ARG_TYPE_RGBA),
        ((1, 0x90, 60, 127), B.ARG_TYPE_MIDI),
        (True, B.ARG_TYPE_TRUE),
        (False, B.ARG_TYPE_FALSE),
        (None, B.ARG_TYPE_NIL),
    ]:
        b.add_arg(value, kind)
    b.add_arg([1, [2.5, "x"], True], None)
    dgram = b.build().dgram
    address, args = addon.osc.message(dgram)
    reference = OscMessage(dgram)
    assert address == reference.address
    assert _plain(args) == _plain(reference.params)
    assert addon.osc.messages(dgram) == [(address, args)]
    assert addon.osc.messages(B(address="/VMC/Ext/Blend/Apply").build().dgram) == [
        ("/VMC/Ext/Blend/Apply", ())
    ]


def test_osc_decoder_opens_nested_bundles_in_order(addon) -> None:
    from pythonosc.osc_bundle import OscBundle
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
    from pythonosc.osc_message_builder import OscMessageBuilder

    def msg(address: str, *args: Any) -> Any:
        b = OscMessageBuilder(address=address)
        for a in args:
            b.add_arg(a)
        return b.build()

    inner = OscBundleBuilder(IMMEDIATELY)
    inner.add_content(msg("/b", 2))
    inner.add_content(msg("/c", "three"))
    outer = OscBundleBuilder(1234567)
    outer.add_content(msg("/a", 1.0))
    outer.add_content(inner.build())
    outer.add_content(msg("/d"))
    dgram = outer.build().dgram

    def flatten(bundle: OscBundle) -> list[tuple[str, list[Any]]]:
        out = []
        for item in bundle:
            out += flatten(item) if isinstance(item, OscBundle) else [(item.address, item.params)]
        return out

    got = [(a, list(p)) for a, p in addon.osc.messages(dgram)]
    assert got == flatten(OscBundle(dgram)) == [("/a", [1.0]), ("/b", [2]), ("/c", ["three"]), ("/d", [])]


def test_osc_decoder_reads_our_own_vmc_frames(addon, rng) -> None:
    from lipsync_studio.io.live_out.vmc import BLEND_APPLY, BLEND_VAL, VmcEncoder

    heads = ["jawOpen", "mouthSmile_L", "mouthSmile_R", "browInnerUp_L", "browInnerUp_R", "eyeBlink_L"]
    for casing in ("arkit", "pascal", "lower"):
        for bundled in (True, False):
            encoder = VmcEncoder(heads, casing=casing, vrm_presets=False, bundled=bundled)
            weights = rng.uniform(0, 1, len(heads))
            frames = addon.vmc.VmcFrames(BLEND_VAL, BLEND_APPLY)
            completed = sum(frames.feed(d) for d in encoder.datagrams(weights))
            assert completed == 1
            sent = np.asarray(encoder.values(weights), dtype=np.float32)
            assert list(frames.latest) == list(encoder.names)
            np.testing.assert_array_equal(np.float32(list(frames.latest.values())), sent)


def test_osc_decoder_refuses_malformed_packets_with_a_reason(addon, rng) -> None:
    from pythonosc.osc_message_builder import OscMessageBuilder

    OscError = addon.osc.OscError
    b = OscMessageBuilder(address="/VMC/Ext/Blend/Val")
    b.add_arg("jawOpen")
    b.add_arg(0.5)
    good = b.build().dgram
    cases = {
        b"": "empty",
        b"hello": "neither",
        b"/VMC/Ext": "terminating zero",
        b"/a\x00\x00,f\x00\x00\x00\x00": "needs 4 bytes",
        b"/a\x00\x00,q\x00\x00": "unknown type tag",
        b"/a\x00\x00sf\x00\x00": "do not start with ','",
        b"/a\x00\x00,]\x00\x00": "never opened",
        b"/a\x00\x00,[\x00\x00": "leave an array open",
        b"/a\x00\x00,b\x00\x00\x00\x00\x00\x10ab\x00\x00": "runs past",
        b"#bundle\x00" + b"\x00" * 8 + b"\x00\x00\x01\x00/VMC": "bundle element",
        b"#bundle\x00" + b"\x00" * 8 + b"\xff\xff\xff\xfc": "bundle element",
        b"#bundle\x00\x00": "shorter than its header",
        b"/a\x00\x00,s\x00\x00\xff\xfe\x00\x00": "not UTF-8",
    }
    for packet, reason in cases.items():
        with pytest.raises(OscError, match=reason):
            addon.osc.messages(packet)
    deep = good
    for _ in range(addon.osc.MAX_BUNDLE_DEPTH + 1):
        deep = b"#bundle\x00" + b"\x00" * 8 + len(deep).to_bytes(4, "big") + deep
    with pytest.raises(OscError, match="nest deeper"):
        addon.osc.messages(deep)
    # Cut short or with bytes flipped, a packet decodes or raises OscError: never anything else.
    for _ in range(2000):
        packet = bytearray(good)
        cut = int(rng.integers(0, len(packet) + 1))
        packet = packet[:cut]
        for at in rng.integers(0, max(cut, 1), size=int(rng.integers(0, 3))):
            if packet:
                packet[int(at) % len(packet)] ^= int(rng.integers(1, 256))
        try:
            addon.osc.messages(bytes(packet))
        except OscError:
            pass


# --- names, commands, options -----------------------------------------------------------------


def test_keys_match_channels_in_any_casing_and_through_arkit_names(addon) -> None:
    arkit = addon.channels.ArkitNames(ARKIT_52)
    head = ["jawOpen", "mouthSmile_L", "mouthSmile_R", "browInnerUp_L", "browInnerUp_R", "eyeBlink_L"]
    keys = ["JawOpen", "mouth_smile_left", "MOUTH_SMILE.R", "browInnerUp", "Blink", "Key 1"]
    m = addon.channels.match(keys, head, arkit)
    assert m.sources == {
        "JawOpen": (0,),
        "mouth_smile_left": (1,),
        "MOUTH_SMILE.R": (2,),
        "browInnerUp": (3, 4),
    }
    assert m.unmatched == ("eyeBlink_L",)
    assert m.values([0.1, 0.2, 0.3, 0.4, 0.8, 0.9])["browInnerUp"] == pytest.approx(0.6)
    # One ARKit channel drives both halves of a split head's key.
    m = addon.channels.match(
        ["browInnerUp_L", "browInnerUp_R", "jaw_open"], ["browinnerup", "jawopen"], arkit
    )
    assert m.sources == {"browInnerUp_L": (0,), "browInnerUp_R": (0,), "jaw_open": (1,)}
    # An exact name wins over a folded one.
    assert addon.channels.match(["jawOpen"], ["JawOpen", "jawOpen"], arkit).sources == {"jawOpen": (1,)}


def test_arkit_names_agree_with_the_exporters(addon) -> None:
    """The add-on's ARKit rule gives the exporters' answer for every name they know."""
    from lipsync_studio.data.heads import load_head

    arkit = addon.channels.ArkitNames(ARKIT_52)
    names = list(ARKIT_52) + [n[:1].upper() + n[1:] for n in ARKIT_52] + [n.lower() for n in ARKIT_52]
    names += [n.replace("Left", "_L").replace("Right", "_R") for n in ARKIT_52]
    names += ["browInnerUp_L", "cheekPuff_R", "Key 1", "Basis", "smile", "jaw"]
    names += list(load_head(None).blendshape_names)
    for name in names:
        assert arkit(name) == arkit_name(name), name


def test_the_command_is_the_preference_else_on_path_else_the_installation(
    addon, tmp_path: Path, monkeypatch
) -> None:
    find, CommandError = addon.command.find_command, addon.command.CommandError
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    with pytest.raises(CommandError, match="not found on PATH or at /no/such/lipsync: install"):
        find("", "/no/such/lipsync")
    with pytest.raises(CommandError, match=r"Preferences > Add-ons > Lipsync Studio"):
        find("", None)
    with pytest.raises(
        CommandError, match="set in the add-on's preferences, /missing/lipsync, does not exist"
    ):
        find("/missing/lipsync", str(LIPSYNC))
    assert find("", str(LIPSYNC)) == str(LIPSYNC)
    on_path = tmp_path / "bin" / "lipsync"
    on_path.parent.mkdir()
    on_path.write_text("#!/bin/sh\nexit 0\n")
    on_path.chmod(0o755)
    monkeypatch.setenv("PATH", str(on_path.parent))
    assert find("", str(LIPSYNC)) == str(on_path)
    assert find(f" {LIPSYNC} ", None) == str(LIPSYNC)
    not_executable = tmp_path / "lipsync.txt"
    not_executable.write_text("")
    with pytest.raises(CommandError, match="is not executable"):
        find(str(not_executable), None)


def test_the_options_a_bake_passes_are_what_lipsync_convert_reads(addon) -> None:
    from lipsync_studio.cli import build_parser

    options = addon.command.ConvertOptions(
        fps=25.0,
        method="proposed",
        solver="qp",
        shapes="mouth",
        history=5,
        articulation=float(np.float32(0.3)),
        beta=float(np.float32(4.2)),
        head="ict",
        model="/m.npz",
        voice="auto",
        name_map="/map.json",
    )
    args = build_parser().parse_args(options.arguments("/a.wav", "/t.json"))
    assert (args.audio, args.output, args.fps, args.method, args.solver, args.shapes) == (
        ["/a.wav"],
        "/t.json",
        25.0,
        "proposed",
        "qp",
        "mouth",
    )
    assert (args.history, args.articulation, args.beta) == (5, 0.3, 4.2)
    assert (args.head, args.model, args.voice, args.name_map) == ("ict", "/m.npz", "auto", "/map.json")
    plain = build_parser().parse_args(
        addon.command.ConvertOptions(
            fps=24.0,
            method="conventional",
            solver="paper",
            shapes="all",
            history=None,
            articulation=0.0,
            beta=10.0,
        ).arguments("/a.wav", "/t.json")
    )
    assert (plain.history, plain.head, plain.model, plain.voice, plain.name_map) == (None,) * 5


def _script(folder: Path, name: str, body: str) -> str:
    path = folder / name
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(0o755)
    return str(path)


def test_a_failing_or_silent_command_is_one_line(addon, tmp_path: Path) -> None:
    options = addon.command.ConvertOptions(
        fps=24.0, method="proposed", solver="paper", shapes="all", history=None, articulation=0.0, beta=10.0
    )
    broken = _script(
        tmp_path,
        "broken",
        'echo "Traceback (most recent call last):" >&2\necho "ImportError: no numpy" >&2\nexit 1\n',
    )
    silent = _script(tmp_path, "silent", "exit 0\n")
    junk = _script(
        tmp_path, "junk", 'while [ $# -gt 0 ]; do [ "$1" = -o ] && echo "{}" > "$2"; shift; done\nexit 0\n'
    )
    not_audio = tmp_path / "notes.wav"
    not_audio.write_text("this is not audio\n")
    expected = {
        (broken, "a.wav"): f"{broken} convert failed (exit 1): ImportError: no numpy",
        (silent, "a.wav"): "the lipsync command exited without writing track.json",
        (junk, "a.wav"): "is not a lipsync-studio.weights version 1 track",
        (str(LIPSYNC), str(not_audio)): "lipsync convert: error:",
    }
    for (cmd, audio), words in expected.items():
        with pytest.raises(addon.command.CommandError) as caught:
            addon.command.run_convert(cmd, audio, options)
        text = str(caught.value)
        assert words in text and "\n" not in text and "Traceback" not in text, text
    with pytest.raises(addon.command.CommandError, match="cannot run /no/such/file"):
        addon.command.ConvertJob("/no/such/file", "a.wav", options).start()


def test_a_running_conversion_can_be_cancelled(addon, tmp_path: Path) -> None:
    options = addon.command.ConvertOptions(
        fps=24.0, method="proposed", solver="paper", shapes="all", history=None, articulation=0.0, beta=10.0
    )
    job = addon.command.ConvertJob(_script(tmp_path, "slow", "sleep 60\n"), "a.wav", options)
    job.start()
    assert not job.done()
    job.cancel()
    assert job.done() and job.cancelled
    assert not job.folder.exists()


def test_the_scene_frame_rate_must_be_one_convert_writes(addon) -> None:
    addon.command.check_frame_rate(30.0, EXPORT_FPS)
    with pytest.raises(addon.command.CommandError, match="29.97 fps .* set Output Properties"):
        addon.command.check_frame_rate(30000 / 1001, EXPORT_FPS)


# --- the VMC receiver (plain sockets) ---------------------------------------------------------


def _vmc_frame(values: dict[str, float], *, bundled: bool = True) -> list[bytes]:
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
    from pythonosc.osc_message_builder import OscMessageBuilder

    messages = []
    for name, value in values.items():
        b = OscMessageBuilder(address="/VMC/Ext/Blend/Val")
        b.add_arg(name)
        b.add_arg(value)
        messages.append(b.build())
    messages.append(OscMessageBuilder(address="/VMC/Ext/Blend/Apply").build())
    if not bundled:
        return [m.dgram for m in messages]
    bundle = OscBundleBuilder(IMMEDIATELY)
    for m in messages:
        bundle.add_content(m)
    return [bundle.build().dgram]


def _receiver(addon, port: int = 0) -> Any:
    p = addon.product.PRODUCT
    return addon.vmc.VmcReceiver(
        port,
        address="127.0.0.1",
        blend_val=p.blend_val,
        blend_apply=p.blend_apply,
        max_datagrams=p.live_max_datagrams,
        receive_buffer=p.live_receive_buffer,
    )


def test_the_receiver_keeps_the_newest_frame_and_reports_bad_packets(addon) -> None:
    import time

    receiver = _receiver(addon)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert receiver.drain().frames == 0
        to = ("127.0.0.1", receiver.port)
        for d in _vmc_frame({"jawOpen": 0.25, "mouthClose": 0.5}) + _vmc_frame(
            {"jawOpen": 0.75}, bundled=False
        ):
            out.sendto(d, to)
        out.sendto(b"garbage", to)
        out.sendto(_vmc_frame({"jawOpen": math.nan})[0], to)
        out.sendto(_vmc_frame({"jawOpen": 7.0})[0], to)  # clamped to [0, 1]
        time.sleep(0.1)
        got = receiver.drain()
        assert (got.datagrams, got.frames, got.bad) == (6, 3, 2)
        # Values persist between frames, as VMC receivers keep them.
        assert got.frame == {"jawOpen": 1.0, "mouthClose": 0.5}
        assert "bad packet from 127.0.0.1" in got.message and "finite number" in got.message
        with pytest.raises(addon.vmc.ReceiverError, match=f"UDP port {receiver.port} is in use"):
            _receiver(addon, receiver.port)
    finally:
        receiver.close()
        out.close()
    _receiver(addon, receiver.port).close()  # closing freed the port
    assert not receiver.is_open and receiver.drain().datagrams == 0


# --- in Blender -------------------------------------------------------------------------------


def run_blender(plan: dict[str, Any], folder: Path, timeout: float = 600) -> dict[str, Any]:
    """Play one scene of the driver in Blender with its user folders in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    plan_file = folder / "plan.json"
    plan_file.write_text(json.dumps(plan))
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(folder / "blender-user"))
    proc = subprocess.run(
        [str(blender_python()), str(DRIVER), str(plan_file)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("DUMP ")]
    if proc.returncode != 0 or not lines:
        raise AssertionError(
            f"Blender failed (exit {proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
        )
    out: dict[str, Any] = json.loads(lines[-1][5:])
    if "error" in out:
        raise AssertionError(f"the driver failed in Blender:\n{out['error']}\n{proc.stdout[-3000:]}")
    return out


@pytest.mark.parametrize("kind", ["legacy", "extension"])
def test_the_addon_installs_and_registers(addon_zip: Path, tmp_path: Path, kind: str) -> None:
    out = run_blender({"scene": "install", "zip": str(addon_zip), "as": kind}, tmp_path)
    assert out["module"].endswith(ADDON_PACKAGE)
    assert out["operators"] == ["bake", "live_start", "live_stop"]
    assert out["panels"] == ["LIPSYNC_PT_bake", "LIPSYNC_PT_bake_options", "LIPSYNC_PT_live"]
    assert out["settings"] == {"method": "proposed", "solver": "paper", "beta": 10.0, "live_port": 39539}
    assert out["drain"].startswith("DrainResult(datagrams=0, frames=0")
    assert out["command_preference"] == ""


def convert(audio: Path, out: Path, *options: str) -> dict[str, Any]:
    """`lipsync convert` run here: the reference a bake must reproduce."""
    assert lipsync(["convert", str(audio), "-o", str(out), *options]) == 0
    track: dict[str, Any] = json.loads(out.read_text())
    return track


def columns(track: dict[str, Any]) -> dict[str, np.ndarray]:
    w = np.asarray(track["weights"], dtype=float)
    return {n: w[:, j] for j, n in enumerate(track["names"])}


def settings(audio: Path, **overrides: Any) -> dict[str, Any]:
    """Every bake setting, the defaults of `lipsync convert` unless overridden."""
    out: dict[str, Any] = {
        "audio_file": str(audio),
        "use_sound_strip": True,
        "head": "default",
        "method": "proposed",
        "history": 0,
        "articulation": 0.0,
        "beta": 10.0,
        "solver": "paper",
        "shapes": "all",
        "voice": "none",
        "name_map": "",
    }
    return out | overrides


FPS, START = 24, 11
ICT_RENAMED = {
    "jawOpen": "JawOpen",
    "mouthClose": "mouth_close",
    "mouthSmile_L": "mouthSmileLeft",
    "mouthSmile_R": "MOUTH_SMILE.R",
    "browInnerUp_L": "BrowInnerUp",
    "browInnerUp_R": "Brow Inner Up",
    "eyeBlink_L": "Blink",
}
"""ICT-FaceKit's keys renamed: other casings, an ARKit name for each half of browInnerUp (each
takes the mean of the two halves), and a key no channel matches."""
MAPPED = {
    "jawOpen": "JawDrop",
    "mouthClose": "LipsTogether",
    "mouthSmile_L": "Smiles",
    "mouthSmile_R": "SmileRightSide",
    "browInnerUp": "BrowsUp",
}
NAME_MAP = {
    "JawDrop": "jawOpen",
    "LipsTogether": "mouthClose",
    "Smiles": ["mouthSmile_L", "mouthSmile_R"],
    "BrowsUp": "browInnerUp",
    "NotOnThisMesh": "jawForward",
}


@pytest.fixture(scope="module")
def first_reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path, Path]:
    """`lipsync convert` of a GRID utterance at the scene's rate with the default options, and
    the default head with its animation as GLB: (track, GLB, audio)."""
    folder = tmp_path_factory.mktemp("first")
    utt = require_shared("grid_s1", "utts", "bbaf2n.wav")
    track = convert(utt, folder / "a.json", "--fps", str(FPS), "--gltf", str(folder / "default.glb"))
    return track, folder / "default.glb", utt


@pytest.fixture(scope="module")
def default_head_bakes(
    addon_zip: Path, first_reference, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, Any]:
    """One Blender session on the default head (imported from our GLB) and copies of it."""
    folder = tmp_path_factory.mktemp("bake_default")
    first, glb, utt = first_reference
    fps = ["--fps", str(FPS)]
    second_options = [
        "--history",
        "5",
        "--articulation",
        "0.5",
        "--beta",
        "4",
        "--solver",
        "qp",
        "--shapes",
        "mouth",
    ]
    second = convert(utt, folder / "b.json", *fps, *second_options)
    (folder / "map.json").write_text(json.dumps(NAME_MAP))
    mapped = convert(utt, folder / "m.json", *fps, "--name-map", str(folder / "map.json"))
    frames = list(range(START, START + len(first["weights"])))
    broken = _script(folder, "broken-lipsync", 'echo "Segmentation fault" >&2\nexit 139\n')
    state = {"do": "state", "frames": frames}
    plan = {
        "scene": "bake",
        "zip": str(addon_zip),
        "fps": FPS,
        "frame_start": START,
        "command": None,
        "steps": [
            {"do": "import", "path": str(glb), "name": "head"},
            state | {"object": "head", "label": "before"},
            {"do": "bake", "object": "head", "label": "first", "options": settings(utt)},
            state | {"object": "head", "label": "first"},
            {
                "do": "bake",
                "object": "head",
                "label": "second",
                "options": settings(
                    utt, audio_file="", history=5, articulation=0.5, beta=4.0, solver="qp", shapes="mouth"
                ),
            },
            state | {"object": "head", "label": "second"},
            {"do": "export_fbx", "object": "head", "path": str(folder / "baked.fbx")},
            {"do": "undo"},
            state | {"object": "head", "label": "one undo"},
            {"do": "undo"},
            state | {"object": "head", "label": "two undos"},
            {"do": "copy", "from": "head", "name": "mapped", "renames": MAPPED},
            {
                "do": "hand_keys",
                "object": "mapped",
                "key": "JawDrop",
                "keys": [[5, 0.25, "CONSTANT"], [200, 0.75, "BEZIER"], [40, 0.5, "CONSTANT"]],
            },
            {
                "do": "bake",
                "object": "mapped",
                "label": "mapped",
                "options": settings(utt, name_map=str(folder / "map.json")),
            },
            state | {"object": "mapped", "label": "mapped"},
            {"do": "cube", "name": "cube", "keys": ["Basis", "Key 1", "Key 2"]},
            {"do": "bake", "object": "cube", "label": "no match", "options": settings(utt)},
            {
                "do": "bake",
                "object": "cube",
                "label": "no match in the map",
                "options": settings(utt, name_map=str(folder / "map.json")),
            },
            {
                "do": "bake",
                "object": "head",
                "label": "edit mode",
                "edit_mode": True,
                "options": settings(utt),
            },
            {"do": "cube", "name": "bare", "keys": []},
            {"do": "bake", "object": "bare", "label": "no keys", "options": settings(utt)},
            {
                "do": "bake",
                "object": "head",
                "label": "missing command",
                "command": "/no/such/lipsync",
                "options": settings(utt),
            },
            {
                "do": "bake",
                "object": "head",
                "label": "broken command",
                "command": broken,
                "options": settings(utt),
            },
            {
                "do": "bake",
                "object": "head",
                "label": "29.97 fps",
                "command": "",
                "fps": [30000, 1001],
                "options": settings(utt),
            },
        ],
    }
    out = run_blender(plan, folder)
    steps = {s["label"]: s for s in out["steps"] if s["do"] in ("bake", "state")}
    baked = {s["label"]: s for s in out["steps"] if s["do"] == "state"}
    return {
        "first": first,
        "second": second,
        "mapped": mapped,
        "frames": frames,
        "steps": steps,
        "states": baked,
        "folder": folder,
        "utt": utt,
        "bakes": {s["label"]: s for s in out["steps"] if s["do"] == "bake"},
    }


def assert_keys_equal_track(
    state: dict[str, Any], track: dict[str, Any], renames: dict[str, str] | None = None
) -> None:
    want = columns(track)
    renames = renames or {}
    keyed = 0
    for channel, values in want.items():
        key = renames.get(channel, channel)
        if key not in state["values"]:
            continue
        got = np.asarray(state["values"][key])
        np.testing.assert_allclose(got, values, atol=TOLERANCE, rtol=0, err_msg=f"{key} <- {channel}")
        keyed += 1
    assert keyed >= 3


def test_a_bake_on_the_default_head_equals_lipsync_convert_at_every_frame(default_head_bakes) -> None:
    b = default_head_bakes
    bake = b["bakes"]["first"]
    assert bake["ok"], bake["message"]
    assert bake["unmatched"] == [] and len(bake["keyed"]) == len(b["first"]["names"])
    state = b["states"]["first"]
    assert set(state["values"]) == set(b["first"]["names"])
    assert_keys_equal_track(state, b["first"])
    assert max(np.max(v) for v in state["values"].values()) > 0.2, "the mouth never moved"
    # One linear key a frame on every shape key.
    assert len(state["keyframes"]) == len(b["first"]["names"])
    for count, interpolation in state["keyframes"].values():
        assert count == len(b["frames"]) and interpolation == ["LINEAR"]


def test_a_bake_from_a_file_adds_its_sound_strip_at_the_start_frame(default_head_bakes) -> None:
    b = default_head_bakes
    strips = b["states"]["first"]["strips"]
    assert [(s["type"], s["frame_start"], Path(s["path"])) for s in strips] == [("SOUND", START, b["utt"])]
    # The second bake took its sound from that strip and added none.
    assert b["states"]["second"]["strips"] == strips


def test_a_second_bake_replaces_the_first(default_head_bakes) -> None:
    b = default_head_bakes
    assert b["bakes"]["second"]["ok"], b["bakes"]["second"]["message"]
    state = b["states"]["second"]
    assert_keys_equal_track(state, b["second"])
    assert not np.allclose(columns(b["second"])["jawOpen"], columns(b["first"])["jawOpen"], atol=0.01)
    for count, _ in state["keyframes"].values():
        assert count == len(b["frames"])
    assert len(json.loads(state["bakes"])) == 1


def test_undo_takes_back_one_bake_at_a_time(default_head_bakes) -> None:
    b = default_head_bakes
    assert_keys_equal_track(b["states"]["one undo"], b["first"])
    gone = b["states"]["two undos"]
    assert gone["keyframes"] == {} and gone["bakes"] is None and gone["strips"] == []
    assert gone["values"] == b["states"]["before"]["values"]


def test_a_mesh_with_other_names_bakes_through_a_name_map(default_head_bakes) -> None:
    b = default_head_bakes
    bake = b["bakes"]["mapped"]
    assert bake["ok"], bake["message"]
    assert sorted(bake["keyed"]) == ["BrowsUp", "JawDrop", "LipsTogether", "Smiles"]
    assert bake["unmatched"] == ["NotOnThisMesh"]
    state = b["states"]["mapped"]
    ref = columns(b["mapped"])
    for key in bake["keyed"]:
        np.testing.assert_allclose(state["values"][key], ref[key], atol=TOLERANCE, err_msg=key)
    # The merged channel is the mean of its two sources.
    first = columns(b["first"])
    np.testing.assert_allclose(
        state["values"]["Smiles"], (first["mouthSmile_L"] + first["mouthSmile_R"]) / 2, atol=2e-6 + TOLERANCE
    )
    assert len(state["keyframes"]) == 4
    # Keys outside the bake's frames are kept as they were; the one inside is replaced.
    count, _, outside = state["keyframes"]['key_blocks["JawDrop"].value']
    assert count == len(b["frames"]) + 2
    assert outside == [[5.0, 0.25, "CONSTANT"], [200.0, 0.75, "BEZIER"]]


def test_a_mesh_without_matching_keys_and_a_missing_command_each_give_one_line(default_head_bakes) -> None:
    bakes = default_head_bakes["bakes"]
    cube = "none of the 2 shape keys of 'cube' (Key 1, Key 2) matches"
    expected = {
        "no match": f"{cube} an ARKit blendshape name",
        "no match in the map": f"{cube} a channel of the name map",
        "no keys": "'bare' has no shape keys to bake onto",
        "edit mode": "'head' is in Edit Mode; go back to Object Mode to bake",
        "missing command": "the lipsync command set in the add-on's preferences, /no/such/lipsync, "
        "does not exist",
        "broken command": "broken-lipsync convert failed (exit 139): Segmentation fault",
        "29.97 fps": "the scene runs at 29.97 fps and lipsync convert writes 24, 25, 30, 50, 60, 100",
    }
    for label, words in expected.items():
        bake = bakes[label]
        assert not bake["ok"], label
        assert words in bake["message"], (label, bake["message"])
        assert "Traceback" not in bake["message"] and len(bake["message"].strip().splitlines()) == 1


def test_an_fbx_blender_exports_from_a_baked_mesh_reads_back_with_the_same_keys(default_head_bakes) -> None:
    b = default_head_bakes
    state = b["states"]["second"]
    frames = [b["frames"][i] for i in (0, 1, 10, 30, len(b["frames"]) // 2, -2, -1)]
    dump = blender_dump("fbx", b["folder"] / "baked.fbx", FPS, frames)
    assert dump["names"] == list(state["values"])
    for f in frames:
        want = [state["values"][n][b["frames"].index(f)] for n in dump["names"]]
        np.testing.assert_allclose(dump["values"][str(f)], want, atol=TOLERANCE, err_msg=f"frame {f}")


@pytest.fixture(scope="module")
def ict_bake(addon_zip: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A bake of the demo onto ICT-FaceKit (imported from our GLB, some keys renamed), and
    `lipsync convert` of the demo with the same options."""
    require_shared("ict_facekit")
    folder = tmp_path_factory.mktemp("bake_ict")
    demo = demo_audio_path()
    options = ["--fps", "25", "--head", "ict", "--method", "conventional", "--solver", "lbfgs"]
    track = convert(demo, folder / "ict.json", *options, "--voice", "auto", "--gltf", str(folder / "ict.glb"))
    frames = list(range(1, 1 + len(track["weights"])))
    ict = settings(demo, head="ict", method="conventional", solver="lbfgs", voice="auto")
    plan = {
        "scene": "bake",
        "zip": str(addon_zip),
        "fps": 25,
        "frame_start": 1,
        "command": str(LIPSYNC),
        "steps": [
            {"do": "import", "path": str(folder / "ict.glb"), "name": "ICT"},
            {"do": "rename", "object": "ICT", "renames": ICT_RENAMED},
            {"do": "bake_modal", "object": "ICT", "label": "cancelled", "options": ict, "cancel": True},
            {"do": "state", "object": "ICT", "label": "cancelled", "frames": frames[:2]},
            {"do": "bake_modal", "object": "ICT", "label": "ict", "options": ict},
            {"do": "state", "object": "ICT", "label": "ict", "frames": frames},
        ],
    }
    out = run_blender(plan, folder)
    steps = out["steps"]
    return {
        "track": track,
        "cancelled": steps[2],
        "after cancel": steps[3],
        "bake": steps[4],
        "state": steps[5],
    }


def test_a_bake_on_the_ict_head_equals_lipsync_convert_at_every_frame(ict_bake) -> None:
    bake, state, track = ict_bake["bake"], ict_bake["state"], ict_bake["track"]
    assert bake["ok"], bake["message"]
    assert len(bake["keyed"]) == 52 and set(state["values"]) == {
        ICT_RENAMED.get(n, n) for n in track["names"]
    }
    ref = columns(track)
    brows = (ref["browInnerUp_L"] + ref["browInnerUp_R"]) / 2
    for channel, values in ref.items():
        key = ICT_RENAMED.get(channel, channel)
        if key == "Blink":
            continue
        want = brows if channel.startswith("browInnerUp") else values
        np.testing.assert_allclose(
            state["values"][key], want, atol=TOLERANCE, rtol=0, err_msg=f"{key} <- {channel}"
        )
    assert [(s["type"], s["frame_start"]) for s in state["strips"]] == [("SOUND", 1)]
    assert max(state["values"]["JawOpen"]) > 0.2


def test_from_the_interface_a_bake_runs_in_the_background_with_progress(ict_bake) -> None:
    bake = ict_bake["bake"]
    assert bake["invoke"] == ["RUNNING_MODAL"] and bake["other_event"] == ["PASS_THROUGH"]
    assert bake["result"] == ["FINISHED"] and bake["polls"] >= 2
    assert bake["progress"] == [["begin", 0, 100], 5, 80, 100, "end"]
    assert "converting" in bake["status"][0] and "Esc cancels" in bake["status"][0]
    assert bake["status"][-1] is None and bake["timers_left"] == 0 and bake["running"] == []
    assert bake["reports"] == [[["WARNING"], bake["message"]]]


def test_esc_cancels_a_bake_and_stops_its_conversion(ict_bake) -> None:
    cancelled = ict_bake["cancelled"]
    assert cancelled["result"] == ["CANCELLED"] and cancelled["polls"] == 0
    assert cancelled["reports"] == [[["WARNING"], "bake cancelled; nothing was keyed"]]
    assert cancelled["child_ended"] and not cancelled["scratch_left"]
    assert cancelled["progress"][-1] == "end" and cancelled["timers_left"] == 0 and cancelled["running"] == []
    after = ict_bake["after cancel"]
    assert after["keyframes"] == {} and after["strips"] == []


def test_keys_in_other_casings_take_their_channels_and_the_rest_are_reported(ict_bake) -> None:
    bake, state = ict_bake["bake"], ict_bake["state"]
    assert {
        "JawOpen",
        "mouth_close",
        "mouthSmileLeft",
        "MOUTH_SMILE.R",
        "BrowInnerUp",
        "Brow Inner Up",
    } <= set(bake["keyed"])
    assert bake["unmatched"] == ["eyeBlink_L"]
    assert "1 channels matched no shape key: eyeBlink_L" in bake["message"]
    assert "Blink" not in bake["keyed"] and 'key_blocks["Blink"].value' not in state["keyframes"]
    assert len(set(state["values"]["Blink"])) == 1, "a key no channel matched was animated"


# --- live -------------------------------------------------------------------------------------


class Capture(threading.Thread):
    """Every datagram sent to a local UDP port, until stopped."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.datagrams: list[bytes] = []
        self.stopping = threading.Event()

    def run(self) -> None:
        while not self.stopping.is_set():
            try:
                self.datagrams.append(self.sock.recv(65536))
            except TimeoutError:
                continue
        self.sock.close()

    def frames(self) -> list[dict[str, float]]:
        """The VMC frames, decoded by python-osc."""
        from pythonosc.osc_bundle import OscBundle
        from pythonosc.osc_message import OscMessage

        values: dict[str, float] = {}
        out = []

        def take(item: Any) -> None:
            if isinstance(item, OscBundle):
                for inner in item:
                    take(inner)
            elif item.address == "/VMC/Ext/Blend/Val":
                values[item.params[0]] = item.params[1]
            elif item.address == "/VMC/Ext/Blend/Apply":
                out.append(dict(values))

        for d in self.datagrams:
            take(OscBundle(d) if OscBundle.dgram_is_bundle(d) else OscMessage(d))
        return out


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


def test_live_mode_drives_the_shape_keys_from_lipsync_live(
    addon_zip: Path, first_reference, tmp_path: Path
) -> None:
    _, glb, utt = first_reference
    capture = Capture()
    capture.start()
    port = free_port()
    plan = {
        "scene": "live",
        "zip": str(addon_zip),
        "head": str(glb),
        "port": port,
        "timeout": 120,
        "live_command": [
            str(LIPSYNC),
            "live",
            "--file",
            str(utt),
            "--vmc",
            f"127.0.0.1:{port}",
            "--vmc",
            f"127.0.0.1:{capture.port}",
            "--output",
            "none",
            "--casing",
            "lower",
        ],
        "one_frame": base64.b64encode(_vmc_frame({"jawopen": 0.75, "mouthclose": 0.25})[0]).decode(),
    }
    try:
        out = run_blender(plan, tmp_path)
    finally:
        capture.stopping.set()
        capture.join(timeout=5)
    assert out["child"]["code"] == 0, out["child"]
    assert "is in use by another program" in out["in_use"] and not out["running_after_in_use"]
    assert out["bad"]["bad"] == 2 and "ignored a bad packet" in out["bad"]["message"]
    assert "2 bad packets" in " ".join(out["bad"]["status"])

    sent = capture.frames()
    assert len(sent) > 200, f"lipsync live sent {len(sent)} frames of a 3 s file"
    applied = out["applied"]
    assert len(applied) >= len(sent) / 2, (
        f"{len(applied)} of {len(sent)} frames applied ({out['drains']} drains)"
    )
    # The frames applied are frames python-osc decoded from the stream, in the order sent.
    stream = [json.dumps(f, sort_keys=True) for f in sent]
    at = 0
    for k, a in enumerate(applied):
        shown = json.dumps(a["frame"], sort_keys=True)
        while at < len(stream) and stream[at] != shown:
            at += 1
        assert at < len(stream), f"frame {k} applied is not one sent (after the one before it)"
        at += 1
    moved = 0.0
    for a in applied:
        for key, value in a["keys"].items():
            assert 0.0 <= value <= 1.0
            name = arkit_name(key)
            want = a["frame"].get(name.lower()) if name else None
            assert want is not None, f"{key} got no VMC name"
            assert value == pytest.approx(want, abs=1e-6), key
        moved = max(moved, a["keys"]["jawOpen"])
    assert moved > 0.1, "the jaw never opened"

    rec = out["recorded"]
    assert rec["frame"] == 7
    assert rec["applied"]["jawOpen"] == 0.75 and rec["applied"]["mouthClose"] == 0.25
    assert rec["keys"]["values"]["jawOpen"] == [0.75]
    assert all(count == 1 for count, _ in rec["keys"]["keyframes"].values())
    assert not out["running_after_stop"] and out["port_free_after_stop"]
