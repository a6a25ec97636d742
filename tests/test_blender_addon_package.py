"""The Blender add-on zip written by `lipsync blender-addon`: one package with its manifest,
bl_info and product file, importing only the standard library and Blender; its plain-Python
parts (channel names, the lipsync command, the convert options and jobs), imported here; and
the add-on installing and registering in Blender 5.0.1 (``bpy`` as a module, from
``packaging/install_readers.sh``) as a legacy add-on and as an extension."""

from __future__ import annotations

import ast
import json
import sys
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest
from blender_helpers import LIPSYNC, run_blender, script

from lipsync_studio import __version__
from lipsync_studio.cli import main as lipsync
from lipsync_studio.commands.blender_addon import ADDON_PACKAGE, addon_files, addon_source
from lipsync_studio.config import EXPORT_FPS, METHODS, SOLVERS
from lipsync_studio.io.export.name_map import ARKIT_52, arkit_name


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


def test_a_failing_or_silent_command_is_one_line(addon, tmp_path: Path) -> None:
    options = addon.command.ConvertOptions(
        fps=24.0, method="proposed", solver="paper", shapes="all", history=None, articulation=0.0, beta=10.0
    )
    broken = script(
        tmp_path,
        "broken",
        'echo "Traceback (most recent call last):" >&2\necho "ImportError: no numpy" >&2\nexit 1\n',
    )
    silent = script(tmp_path, "silent", "exit 0\n")
    junk = script(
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
    job = addon.command.ConvertJob(script(tmp_path, "slow", "sleep 60\n"), "a.wav", options)
    job.start()
    assert not job.done()
    job.cancel()
    assert job.done() and job.cancelled
    assert not job.folder.exists()


def test_the_scene_frame_rate_must_be_one_convert_writes(addon) -> None:
    addon.command.check_frame_rate(30.0, EXPORT_FPS)
    with pytest.raises(addon.command.CommandError, match="29.97 fps .* set Output Properties"):
        addon.command.check_frame_rate(30000 / 1001, EXPORT_FPS)


@pytest.mark.parametrize("kind", ["legacy", "extension"])
def test_the_addon_installs_and_registers(addon_zip: Path, tmp_path: Path, kind: str) -> None:
    out = run_blender({"scene": "install", "zip": str(addon_zip), "as": kind}, tmp_path)
    assert out["module"].endswith(ADDON_PACKAGE)
    assert out["operators"] == ["bake", "live_start", "live_stop"]
    assert out["panels"] == ["LIPSYNC_PT_bake", "LIPSYNC_PT_bake_options", "LIPSYNC_PT_live"]
    assert out["settings"] == {"method": "proposed", "solver": "paper", "beta": 10.0, "live_port": 39539}
    assert out["drain"].startswith("DrainResult(datagrams=0, frames=0")
    assert out["command_preference"] == ""
