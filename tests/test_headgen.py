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
    from lipsync_studio.headgen import main

    out = tmp_path / "head.npz"
    assert main(["-o", str(out)]) == 0
    built, committed = load_head(out), load_head()
    np.testing.assert_allclose(built.neutral, committed.neutral, atol=1e-5)
    np.testing.assert_allclose(built.deltas, committed.deltas, atol=1e-5)
    np.testing.assert_array_equal(built.landmark_vertices, committed.landmark_vertices)
    # The build is deterministic: every stored array, dtype and all, is the shipped one.
    with np.load(out, allow_pickle=False) as new, np.load(default_head_path(), allow_pickle=False) as old:
        assert sorted(new.files) == sorted(old.files)
        for key in old.files:
            assert new[key].dtype == old[key].dtype, key
            np.testing.assert_array_equal(new[key], old[key], err_msg=key)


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
