"""Long jobs for the app in a child process: spawned, at a lower CPU priority, reporting progress
over a pipe, and cancelled at any moment by terminating the child.

A GUI needs this for EM and tracking: scikit-learn's EM and dlib hold the GIL for long
stretches, which a thread beside the event loop would turn into stalls. The L retrain
(``pipeline.retrain``) and the new-speaker flow (``pipeline.new_speaker``) both run here.

The job is a module-level function ``work(spec, progress) -> dict`` (picklable, as spawn needs);
what it returns is the outcome the parent gets back. A ``LipsyncError`` in the child comes back
as ``{"error": message, "kind": class name}``, which :func:`raise_child_error` raises again in
the parent as the same class of :mod:`lipsync_studio.errors`.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from collections.abc import Callable, Mapping
from typing import Any

from lipsync_studio.errors import LipsyncError, error_class

logger = logging.getLogger(__name__)

CHILD_NICE = 10
"""How much lower the child's CPU priority is (POSIX nice), so the app stays smooth."""
CHILD_THREADS = 1
"""Threads of each of the child's thread pools (BLAS, OpenMP)."""
POLL_SECONDS = 0.1
"""How often the parent checks ``should_stop`` while the child works."""

Progress = Callable[[str, int, int], None]
"""``progress(stage, done, total)``."""
Work = Callable[[dict[str, Any], Progress], dict[str, Any]]


def run_in_child(
    work: Work,
    spec: dict[str, Any],
    *,
    name: str,
    what: str,
    progress: Progress | None = None,
    should_stop: Callable[[], bool] | None = None,
    cancelled: Callable[[], LipsyncError],
) -> dict[str, Any]:
    """Run ``work(spec, progress)`` in a spawned child process and wait for its outcome.

    Parameters
    ----------
    work : a module-level function, the job
    spec : dict, its picklable arguments
    name : str, the child process's name
    what : str, the job in words for messages ("training L=3")
    progress : called in this process with each ``(stage, done, total)`` the child reports
    should_stop : polled every ``POLL_SECONDS``; when it turns True the child is terminated
        and ``cancelled()`` is raised
    cancelled : makes the exception a cancel raises

    Returns
    -------
    dict, what ``work`` returned, or ``{"error": ..., "kind": ...}`` for an error in the child
    (see :func:`raise_child_error`); a child that died without a word raises ``LipsyncError``.
    """
    # Spawn, not fork: a forked copy of a GUI process (Qt, GL, threads) is unsafe, and spawn
    # also works in the frozen app (its entry point calls multiprocessing.freeze_support()).
    context = multiprocessing.get_context("spawn")
    receiver, sender = context.Pipe(duplex=False)
    child = context.Process(target=_child_main, args=(work, spec, sender, what), name=name)
    child.start()
    sender.close()
    outcome: dict[str, Any] = {}
    try:
        while True:
            if should_stop is not None and should_stop():
                raise cancelled()
            if not receiver.poll(POLL_SECONDS):
                if not child.is_alive() and not receiver.poll(0):
                    break
                continue
            try:
                message = receiver.recv()
            except EOFError:
                break
            if "stage" in message:
                if progress:
                    progress(str(message["stage"]), int(message["done"]), int(message["total"]))
            else:
                outcome = message
                break
    finally:
        if outcome:
            child.join(10)  # it has reported; let it exit by itself
        if child.is_alive():
            child.terminate()
        child.join(10)
        if child.is_alive():
            child.kill()
            child.join()
        receiver.close()
    if not outcome:
        raise LipsyncError(
            f"{what} stopped unexpectedly (exit status {child.exitcode}); "
            "see the log file and the app's standard error"
        )
    return outcome


def raise_child_error(outcome: Mapping[str, Any]) -> None:
    """Raise an error the child reported as its own class (``errors.error_class``), else do nothing."""
    if "error" in outcome:
        raise error_class(str(outcome.get("kind")))(str(outcome["error"]))


def _child_main(work: Work, spec: dict[str, Any], sender: Any, what: str) -> None:
    """The child: lower its priority, keep its thread pools (BLAS, OpenMP) to one thread so a
    core stays free for the app's window, run the job, and send back its outcome or its error."""
    from threadpoolctl import threadpool_limits

    logging.basicConfig(level=logging.WARNING)
    if hasattr(os, "nice"):
        try:
            os.nice(CHILD_NICE)
        except OSError:
            logger.info("could not lower the priority of the process %s", what)

    def report(stage: str, done: int, total: int) -> None:
        sender.send({"stage": stage, "done": done, "total": total})

    try:
        with threadpool_limits(limits=CHILD_THREADS):
            outcome = work(spec, report)
    except LipsyncError as exc:
        sender.send({"error": str(exc), "kind": type(exc).__name__})
        return
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises it
        logger.exception("%s failed", what)
        sender.send({"error": f"{what} failed: {exc!r}", "kind": "LipsyncError"})
        return
    sender.send(outcome)
