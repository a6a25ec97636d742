"""Shared argument parsing and progress helpers for the subcommands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from lipsync_studio.errors import ParameterError


def int_list(text: str) -> tuple[int, ...]:
    """'1,2,4' -> (1, 2, 4)."""
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one integer")
    return values


def name_list(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def tqdm_progress(desc: str, unit: str = "it") -> tuple[Callable[..., None], Callable[[], None]]:
    """A (update(done, total, *info), close()) pair drawing one tqdm bar on stderr."""
    from tqdm import tqdm

    bar: dict[str, Any] = {}

    def update(done: int, total: int, *info: object) -> None:
        if "bar" not in bar:
            # Redrawn ten times a second on a terminal; into a log or a pipe, every 10 s at most.
            interactive = sys.stderr.isatty()
            bar["bar"] = tqdm(
                total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=True,
                mininterval=0.1 if interactive else 10.0,
            )  # fmt: skip
        b = bar["bar"]
        b.total = total
        if info:
            b.set_postfix_str(str(info[-1]), refresh=False)
        b.update(done - b.n)

    def close() -> None:
        if "bar" in bar:
            bar["bar"].close()

    return update, close


@contextmanager
def progress_bar(desc: str, unit: str = "it") -> Iterator[Callable[..., None]]:
    """``tqdm_progress`` as a context: the bar is closed even when the work fails, so an error
    message starts its own line."""
    update, close = tqdm_progress(desc, unit)
    try:
        yield update
    finally:
        close()


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    return value


def check_methods(methods: tuple[str, ...], allowed: tuple[str, ...]) -> tuple[str, ...]:
    for m in methods:
        if m not in allowed:
            raise ParameterError(f"unknown method {m!r}; choose from {', '.join(allowed)}")
    return methods
