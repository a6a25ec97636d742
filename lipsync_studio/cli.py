"""The `lipsync` command line: track, import-take, train, evaluate, crossval, adapt, convert, batch,
live, render, export, bench.

Every subcommand lives in ``lipsync_studio.commands``, and ``bench`` in ``lipsync_studio.bench``
(which nothing the commands or the app run imports); this module only dispatches. Any
``LipsyncError`` becomes one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence

from lipsync_studio import __version__
from lipsync_studio.bench import command as bench_command
from lipsync_studio.errors import LipsyncError

_COMMANDS = (
    "track",
    "import-take",
    "train",
    "evaluate",
    "crossval",
    "adapt",
    "convert",
    "batch",
    "live",
    "render",
    "export",
    "blender-addon",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    import importlib

    parser = _Parser(prog="lipsync", description="Speech-driven facial animation (Luo et al. 2014).")
    parser.add_argument("--version", action="version", version=f"lipsync-studio {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details to stderr")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in _COMMANDS:
        module_name = f"lipsync_studio.commands.{name.replace('-', '_')}"
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        module.add_parser(sub)
    bench_command.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("PYTHONWARNINGS", "ignore::UserWarning")
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    import warnings

    warnings.filterwarnings("ignore", module="sklearn")
    try:
        return int(args.run(args) or 0)
    except LipsyncError as exc:
        print(f"lipsync {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lipsync {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.verbose:
            raise
        logging.getLogger(__name__).debug("internal error", exc_info=True)
        print(
            f"lipsync {args.command}: internal error: {type(exc).__name__}: {exc} "
            "(run with -v for the traceback and report it)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
