"""Batches on a real Dask LocalCluster of two worker processes on loopback.

One module-scoped cluster serves every test (its start-up is paid once); the tests join it by
its tcp:// address, as a user joins `dask scheduler`. Lines are 1 s cuts of the bundled demo.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import pytest
import soundfile as sf

from lipsync_studio.config import ConvertConfig
from lipsync_studio.io.audio import load_audio
from lipsync_studio.io.model_file import load_model, save_model
from lipsync_studio.pipeline.batch import LineSettings, read_lines, run_batch
from lipsync_studio.resources import default_model_path, demo_audio_path

LINES = 200
SETTINGS = LineSettings(config=ConvertConfig(fps=30.0))


@pytest.fixture(scope="module")
def cluster() -> Iterator[tuple[str, tuple[Any, set[int]]]]:
    """(address, client) of a LocalCluster of 2 single-thread worker processes on 127.0.0.1."""
    from distributed import Client, LocalCluster

    from lipsync_studio.pipeline.cluster import environment_kept

    with (
        environment_kept(),
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address="127.0.0.1:0", silence_logs=40,
        ) as lc,
        Client(lc) as client,
    ):  # fmt: skip
        pids: set[int] = set()
        yield lc.scheduler_address, (client, pids)
        pids.update(client.run(os.getpid).values())
    for pid in pids:
        assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE, (
            f"worker process {pid} outlived its cluster"
        )


def _cut(samples: np.ndarray, rate: int, rng: np.random.Generator, seconds: float = 1.0) -> np.ndarray:
    length = int(seconds * rate)
    offset = int(rng.integers(0, len(samples) - length))
    return samples[offset : offset + length]


@pytest.fixture(scope="module")
def manifest(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 200-line manifest of 1 s WAVs; lines 1-10 use model_b.npz (a copy of the bundled model)."""
    root = tmp_path_factory.mktemp("manifest")
    demo = load_audio(demo_audio_path())
    rng = np.random.default_rng(7)
    (root / "lines").mkdir()
    rows = ["path,model"]
    for k in range(LINES):
        sf.write(
            str(root / "lines" / f"l{k:03d}.wav"), _cut(demo.samples, demo.sample_rate, rng), demo.sample_rate
        )
        rows.append(f"lines/l{k:03d}.wav,{'model_b.npz' if k < 10 else ''}")
    (root / "model_b.npz").write_bytes(default_model_path().read_bytes())
    (root / "lines.csv").write_text("\n".join(rows) + "\n")
    return root / "lines.csv"


def _weights(out: Path, name: str) -> np.ndarray:
    return np.asarray(json.loads((out / f"{name}.json").read_text())["weights"], dtype=float)


def _mtimes(out: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (out / "lines").glob("*.json")}


@pytest.fixture(scope="module")
def local_out(manifest: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The manifest converted by the local path (in this process: no pool to start), the
    reference for the cluster."""
    out = tmp_path_factory.mktemp("local")
    result = run_batch(read_lines(manifest, SETTINGS), out, jobs=1)
    assert result.counts == {"converted": LINES, "skipped": 0, "failed": 0}
    return out


@pytest.mark.slow
def test_cluster_equals_local_then_resumes_and_redoes_only_changes(
    cluster: tuple[str, tuple[Any, set[int]]], manifest: Path, local_out: Path, tmp_path: Path
) -> None:
    address, _ = cluster
    out = tmp_path / "out"
    lines = read_lines(manifest, SETTINGS)
    first = run_batch(lines, out, scheduler=address, report=out / "report.json")
    assert first.counts == {"converted": LINES, "skipped": 0, "failed": 0}
    assert first.workers == 2
    for line in lines:
        a, b = _weights(local_out, line.name), _weights(out, line.name)
        assert a.shape == b.shape and a.shape[0] == 30
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)
    report = json.loads((out / "report.json").read_text())
    assert report["summary"]["converted"] == LINES
    assert report["summary"]["audio_seconds"] == pytest.approx(LINES * 1.0, rel=1e-3)

    stamps = _mtimes(out)
    again = run_batch(read_lines(manifest, SETTINGS), out, scheduler=address)
    assert again.counts == {"converted": 0, "skipped": LINES, "failed": 0}
    assert _mtimes(out) == stamps

    # A model with other bytes (same numbers, another note in its header) and one new take.
    model = load_model(manifest.parent / "model_b.npz")
    save_model(replace(model, meta={**model.meta, "note": "re-exported"}), manifest.parent / "model_b.npz")
    demo = load_audio(demo_audio_path())
    changed = manifest.parent / "lines" / "l150.wav"
    before = _weights(out, "lines/l150")
    sf.write(str(changed), _cut(demo.samples, demo.sample_rate, np.random.default_rng(99)), demo.sample_rate)
    third = run_batch(read_lines(manifest, SETTINGS), out, scheduler=address)
    redone = {r.name for r in third.rows if r.status == "converted"}
    assert redone == {f"lines/l{k:03d}" for k in [*range(10), 150]}
    assert third.count("skipped") == LINES - 11
    after = _mtimes(out)
    assert {n for n in stamps if after[n] != stamps[n]} == {f"l{k:03d}.json" for k in [*range(10), 150]}
    assert not np.allclose(_weights(out, "lines/l150"), before)
    np.testing.assert_array_equal(_weights(out, "lines/l000"), _weights(local_out, "lines/l000"))


@pytest.mark.slow
def test_killed_worker_loses_nothing_and_bad_file_is_reported(
    cluster: tuple[str, tuple[Any, set[int]]], manifest: Path, local_out: Path, tmp_path: Path
) -> None:
    address, (client, pids) = cluster
    (tmp_path / "broken.wav").write_text("not audio")
    rows = ["path"] + [str(manifest.parent / "lines" / f"l{k:03d}.wav") for k in range(10, 50)]
    rows.insert(6, str(tmp_path / "broken.wav"))
    (tmp_path / "m.csv").write_text("\n".join(rows) + "\n")
    workers = client.run(os.getpid)
    pids.update(workers.values())
    victim = sorted(workers.values())[0]
    killed: list[int] = []

    def kill_once(done: int, total: int, name: str) -> None:
        if done == 4 and not killed:
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)

    out = tmp_path / "out"
    # Scattered: the model goes to both workers once, the audio with its line (no shared files).
    result = run_batch(
        read_lines(tmp_path / "m.csv", SETTINGS), out, scheduler=address, ship="scatter",
        progress=kill_once, report=out / "report.csv",
    )  # fmt: skip
    assert killed, "the batch finished before a worker could be killed"
    assert not psutil.pid_exists(victim) or psutil.Process(victim).status() == psutil.STATUS_ZOMBIE
    assert result.counts == {"converted": 40, "skipped": 0, "failed": 1}
    (bad,) = [r for r in result.rows if r.status == "failed"]
    assert "broken.wav" in bad.error and bad.name == "broken"
    for k in range(10, 50):
        np.testing.assert_array_equal(_weights(out, f"l{k:03d}"), _weights(local_out, f"lines/l{k:03d}"))
    assert not list(out.rglob("*.part")), "no temporary file is left behind"
    report = (out / "report.csv").read_text().splitlines()
    assert len(report) == 42 and report[6].split(",")[3] == "failed"
    pids.update(client.run(os.getpid).values())


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("command", ["batch", "crossval"])
def test_unreachable_scheduler_is_one_line_before_any_work(
    command: str, manifest: Path, tmp_path: Path
) -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"
    source = str(manifest) if command == "batch" else str(manifest.parent / "no_corpus_needed")
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", command, source, "-o", str(out), "--scheduler", address],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot reach the Dask scheduler at " + address in lines[0]
    assert not out.exists()
