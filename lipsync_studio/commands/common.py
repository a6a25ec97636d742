"""Shared argument parsing and progress helpers for the subcommands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from lipsync_studio.errors import ParameterError

if TYPE_CHECKING:
    from lipsync_studio.config import ConvertConfig, FeatureConfig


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


@contextmanager
def stage_bars(units: Mapping[str, str]) -> Iterator[Callable[[str, int, int], None]]:
    """A ``progress(stage, done, total)`` drawing one bar per stage of ``units`` (stage -> unit),
    each closed as the next one starts; other stages draw nothing (they draw their own)."""
    bars: dict[str, tuple[Callable[..., None], Callable[[], None]]] = {}

    def progress(stage: str, done: int, total: int) -> None:
        if stage not in units:
            return
        if stage not in bars:
            for _, close in bars.values():
                close()
            bars[stage] = tqdm_progress(stage, units[stage])
        bars[stage][0](done, total)

    try:
        yield progress
    finally:
        for _, close in bars.values():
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


FRONT_ENDS = ("default", "paper")
"""``--front-end``: the default (running CMVN, with the context options) or the paper's
absolute MFCCs (no normalisation, the 1e-7 floor, no context), for reproducing its Fig. 5."""


def add_vtln_option(p: argparse.ArgumentParser) -> None:
    """``--vtln auto|off``: how a voice with no calibration is heard (``ConvertConfig.vtln``)."""
    from lipsync_studio.config import VTLN_MODES, ConvertConfig

    p.add_argument(
        "--vtln",
        choices=VTLN_MODES,
        default=ConvertConfig().vtln,
        help="auto: a voice with no calibration is heard through its own vocal-tract warp (found from "
        "a file's speech, or live as it is heard); off: through the model's own filterbank",
    )


def add_front_end_options(p: argparse.ArgumentParser) -> None:
    """The MFCC front end a model is trained with: ``--front-end`` and the acoustic context."""
    from lipsync_studio.config import FeatureConfig

    d = FeatureConfig()
    p.add_argument(
        "--front-end",
        choices=FRONT_ENDS,
        default="default",
        help="default: running CMVN and acoustic context; paper: absolute MFCCs as in the paper",
    )
    p.add_argument(
        "--context-past",
        type=int,
        default=d.context_past,
        metavar="P",
        help="past MFCC frames stacked with each frame (acoustic context, reduced by PCA)",
    )
    p.add_argument(
        "--context-ahead",
        type=int,
        default=d.context_ahead,
        metavar="D",
        help="frames of look-ahead stacked with each frame (D x 10 ms of latency: such a model "
        "converts files, not the live microphone)",
    )
    p.add_argument(
        "--context-dims",
        type=int,
        default=d.context_dims,
        metavar="Q",
        help="features the stacked frames are reduced to by PCA",
    )


def front_end_config(args: argparse.Namespace) -> FeatureConfig:
    """The ``FeatureConfig`` of ``add_front_end_options``' options."""
    from lipsync_studio.config import PAPER_FRONT_END, FeatureConfig

    if args.front_end == "paper":
        return FeatureConfig(**PAPER_FRONT_END)  # type: ignore[arg-type]
    return FeatureConfig(
        context_past=args.context_past, context_ahead=args.context_ahead, context_dims=args.context_dims
    )


def convert_config(args: argparse.Namespace) -> ConvertConfig:
    """The conversion settings of `lipsync convert` and `lipsync batch` from their options (a
    command without ``--r`` keeps the solver's default r)."""
    from dataclasses import replace

    from lipsync_studio.config import ConvertConfig, SolverConfig

    solver = SolverConfig(beta=args.beta, max_iter=args.max_iter, solver=args.solver, shapes=args.shapes)
    if getattr(args, "r", None) is not None:
        solver = replace(solver, r=args.r)
    return ConvertConfig(
        method=args.method,
        history=args.history,
        articulation=args.articulation,
        fps=args.fps,
        vtln=args.vtln,
        solver=solver,
    )
