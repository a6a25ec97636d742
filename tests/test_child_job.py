"""Long jobs in a child process (``pipeline.child_job``): progress comes back in order, the child
runs niced with one thread per thread pool, its errors come back as their own class, and a cancel
ends it."""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
import pytest

from lipsync_studio.errors import LipsyncError, RetrainCancelled, VideoFileError
from lipsync_studio.pipeline.child_job import CHILD_NICE, CHILD_THREADS, raise_child_error, run_in_child


def report_and_describe(spec: dict[str, Any], progress: Any) -> dict[str, Any]:
    """In the child: report ``spec["steps"]`` steps, then say how the child runs."""
    from threadpoolctl import threadpool_info

    for k in range(spec["steps"]):
        progress("counting", k + 1, spec["steps"])
    a = np.ones((200, 200))
    return {
        "nice": os.nice(0),
        "pid": os.getpid(),
        "pools": [(p["user_api"], p["num_threads"]) for p in threadpool_info()],
        "product": float((a @ a)[0, 0]),
    }


def fail_with(spec: dict[str, Any], progress: Any) -> dict[str, Any]:
    if spec["kind"] == "video":
        raise VideoFileError("clip.mp4: no frames")
    raise RuntimeError("something unforeseen")


def wait_forever(spec: dict[str, Any], progress: Any) -> dict[str, Any]:
    progress("waiting", 0, 1)
    while True:
        time.sleep(0.05)


def cancelled() -> LipsyncError:
    return RetrainCancelled("cancelled")


def test_the_child_reports_in_order_runs_niced_on_one_thread_per_pool() -> None:
    seen: list[tuple[str, int, int]] = []
    outcome = run_in_child(
        report_and_describe,
        {"steps": 5},
        name="lipsync-test-child",
        what="counting",
        progress=lambda *step: seen.append(step),
        cancelled=cancelled,
    )
    assert seen == [("counting", k, 5) for k in range(1, 6)]
    assert outcome["pid"] != os.getpid()
    assert outcome["nice"] == min(os.nice(0) + CHILD_NICE, 19)
    assert outcome["pools"], "numpy's BLAS is visible to threadpoolctl in the child"
    assert all(threads == CHILD_THREADS for _, threads in outcome["pools"]), outcome["pools"]
    assert outcome["product"] == 200.0


@pytest.mark.parametrize(
    ("kind", "expected", "message"),
    [("video", VideoFileError, "clip.mp4: no frames"), ("other", LipsyncError, "something unforeseen")],
)
def test_an_error_in_the_child_comes_back_as_its_class(kind: str, expected: type, message: str) -> None:
    outcome = run_in_child(
        fail_with, {"kind": kind}, name="lipsync-test-child", what="failing", cancelled=cancelled
    )
    with pytest.raises(expected, match=message):
        raise_child_error(outcome)


def test_a_cancel_ends_the_child() -> None:
    asked = time.monotonic() + 1.0
    started = time.monotonic()
    with pytest.raises(RetrainCancelled):
        run_in_child(
            wait_forever,
            {},
            name="lipsync-test-child",
            what="waiting",
            should_stop=lambda: time.monotonic() > asked,
            cancelled=cancelled,
        )
    assert time.monotonic() - started < 30.0
