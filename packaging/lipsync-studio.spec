# PyInstaller spec: a one-folder build of Lipsync Studio with two executables side by side,
#   dist/lipsync-studio/lipsync-studio   the desktop app   (lipsync_studio.ui.app:main)
#   dist/lipsync-studio/lipsync          the command line  (lipsync_studio.cli:main)
# sharing one _internal/ folder of libraries, the bundled assets, the shaders and the JSON schema.
#
# Build with `bash packaging/build_app.sh` (it runs `pyinstaller packaging/lipsync-studio.spec`
# with --distpath/--workpath under the repo).
#
# One Analysis covers both entry scripts, so the dependency graph is computed once; each EXE then
# takes the run-time hooks plus its own script. Building two Analyses would double the slowest step.
# ruff: noqa

import sys
from pathlib import Path

from PyInstaller.utils.hooks import collect_data_files, collect_submodules

REPO = Path(SPECPATH).resolve().parent  # noqa: F821 - SPECPATH is set by PyInstaller
PACKAGING = REPO / "packaging"
ICON = REPO / "assets" / "icons" / "lipsync-studio.png"
# Executables carry an icon only on Windows and macOS (PyInstaller converts the PNG with Pillow);
# on Linux the .desktop file names it.
EXE_ICON = str(ICON) if sys.platform in ("win32", "darwin") else None

# Where resources.py, renderer.py, json_track.py and `lipsync blender-addon` look for them in the
# frozen app: <_internal>/lipsync_studio/assets, .../render/shaders, .../io/schemas, .../blender_addon
# (the Blender add-on's source, zipped as it is, never imported by the app).
datas = [
    (str(REPO / "assets"), "lipsync_studio/assets"),
    (str(REPO / "lipsync_studio" / "render" / "shaders"), "lipsync_studio/render/shaders"),
    (str(REPO / "lipsync_studio" / "io" / "schemas"), "lipsync_studio/io/schemas"),
    (str(REPO / "lipsync_studio" / "blender_addon"), "lipsync_studio/blender_addon"),
]
# librosa resolves its public names through lazy_loader stubs (__init__.pyi files read at import
# time) and ships example/filter data; the contrib hook collects the data, the stubs need asking.
datas += collect_data_files("librosa", includes=["**/*.pyi"])
datas += collect_data_files("lazy_loader")
datas += collect_data_files("pygltflib")

hiddenimports = [
    # The CLI imports its subcommands by name (cli.build_parser), invisible to the import graph.
    # headgen only builds assets/heads/default_head.npz at development time: not shipped.
    *collect_submodules("lipsync_studio", filter=lambda name: not name.startswith("lipsync_studio.headgen")),
    # moderngl picks its context backend at run time: x11/GLX for the widget's context,
    # EGL for the headless renderer (`lipsync render`, benchmarks).
    "glcontext",
    "glcontext.x11",
    "glcontext.egl",
    "glcontext.empty",
    "moderngl.mgl",
    # platformdirs chooses its platform module at import time.
    "platformdirs.unix",
    # soxr is librosa's default resampler, reached only through lazy_loader.
    "soxr",
]

excludes = [
    # Never used by the app, and large: Tk, notebooks, test runners and their plugins.
    "tkinter",
    "_tkinter",
    "IPython",
    "jupyter_client",
    "ipykernel",
    "pytest",
    "_pytest",
    "pytestqt",
    "mypy",
    "ruff",
    "importlinter",
    # Other Qt bindings that pyqtgraph/matplotlib could otherwise pick up next to PySide6.
    "PyQt5",
    "PyQt6",
    "PySide2",
    # Optional array back ends that scikit-learn/scipy probe for; the app never takes them.
    # (numba.cuda stays: numba's dispatcher needs its _devicearray extension even on CPU.)
    "cupy",
    "torch",
    "tensorflow",
]

a = Analysis(  # noqa: F821
    [str(PACKAGING / "entry_gui.py"), str(PACKAGING / "entry_cli.py")],
    pathex=[str(REPO)],
    binaries=[],
    datas=datas,
    hiddenimports=hiddenimports,
    hookspath=[],
    hooksconfig={},
    runtime_hooks=[],
    excludes=excludes,
    noarchive=False,
    optimize=0,
)
pyz = PYZ(a.pure)  # noqa: F821


def scripts_without(script: str) -> list:
    """The run-time hooks and program scripts of ``a`` less the other executable's entry script."""
    return [entry for entry in a.scripts if entry[0] != script]


gui = EXE(  # noqa: F821
    pyz,
    scripts_without("entry_cli"),
    [],
    exclude_binaries=True,
    name="lipsync-studio",
    debug=False,
    bootloader_ignore_signals=False,
    strip=False,
    upx=False,
    console=False,
    icon=EXE_ICON,
)
cli = EXE(  # noqa: F821
    pyz,
    scripts_without("entry_gui"),
    [],
    exclude_binaries=True,
    name="lipsync",
    debug=False,
    bootloader_ignore_signals=False,
    strip=False,
    upx=False,
    console=True,
    icon=EXE_ICON,
)
coll = COLLECT(  # noqa: F821
    gui,
    cli,
    a.binaries,
    a.datas,
    strip=False,
    upx=False,
    name="lipsync-studio",
)
