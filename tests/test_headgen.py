"""The default-head generator (lipsync_studio.headgen) against the head the package ships."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.data.heads import load_head
from lipsync_studio.resources import default_head_path


@pytest.mark.slow
def test_builder_reproduces_the_committed_asset(tmp_path: Path) -> None:
    """What any machine builds is the shipped head: the same mesh, names, materials and landmark
    vertices exactly, and the same positions and shapes to 1e-5 cm (what the file's float32 and
    its sparse deltas keep). The build's floating point differs from machine to machine in the
    last bits only; every choice it makes breaks ties by a rule, not by those bits."""
    from lipsync_studio.headgen import main

    out = tmp_path / "head.npz"
    assert main(["-o", str(out)]) == 0
    built, committed = load_head(out), load_head()
    np.testing.assert_array_equal(built.landmark_vertices, committed.landmark_vertices)
    np.testing.assert_array_equal(built.triangles, committed.triangles)
    np.testing.assert_array_equal(built.face_material, committed.face_material)
    assert built.blendshape_names == committed.blendshape_names
    assert built.materials == committed.materials
    np.testing.assert_allclose(built.neutral, committed.neutral, rtol=0, atol=1e-5)
    np.testing.assert_allclose(built.deltas, committed.deltas, rtol=0, atol=1e-5)
    with np.load(out, allow_pickle=False) as new, np.load(default_head_path(), allow_pickle=False) as old:
        assert sorted(new.files) == sorted(old.files)
        for key in old.files:
            assert (new[key].dtype, new[key].shape[1:]) == (old[key].dtype, old[key].shape[1:]), key


def test_the_generator_runs_as_a_module() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.headgen", "--help"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert "--output" in done.stdout


def test_the_application_does_not_load_the_generator() -> None:
    # Loading the bundled head, as the app and the CLI do, must not pull in the build-time tool.
    code = (
        "import sys; from lipsync_studio.data.heads import load_head; load_head(); "
        "import lipsync_studio.cli; print(sorted(m for m in sys.modules if 'headgen' in m))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


@pytest.mark.parametrize("rounding", [-1e-13, 0.0, 1e-13])
def test_a_choice_between_mirror_twins_does_not_follow_rounding(rounding: float) -> None:
    from lipsync_studio.headgen.geometry import pick

    # Vertices 4 and 6 are twins either side of the mid-line vertex 5; the twins stand out
    # further than it, so one of them is the outline point whichever rounding the machine gave.
    radius = np.array([9.0, 9.4 + rounding, 9.3, 9.4])
    assert pick(np.array([3, 4, 5, 6]), -radius) == 4
    assert pick(np.array([False, True, True, False, True]), np.array([2.0, 1.0, 1.0 + 1e-3])) == 2
