"""The ``gaitlab`` command line.

Every sub-command lives in its own module of :mod:`gaitlab.cli.commands`.  Errors a user
can provoke (:class:`~gaitlab.errors.GaitlabError`) are printed as one line on standard
error, never as a traceback; the exit status is 1 for such an error, 2 for bad usage or
partial failure (as each command documents), 130 for an interrupt.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from importlib.metadata import entry_points

from gaitlab import __version__
from gaitlab.errors import GaitlabError, JobCancelled

__all__ = ["main", "build_parser", "COMMAND_MODULES"]

#: The core's sub-command modules (in :mod:`gaitlab.cli.commands`), in the order
#: ``gaitlab --help`` lists them.
COMMAND_MODULES = (
    "import_",
    "list_",
    "info",
    "analyze",
    "adapt",
    "study",
    "compare",
    "resynthesize",
    "sample",
)

#: Entry-point group through which other installed packages add sub-commands: the
#: desktop application (``gaitlab_ui``) adds ``gui`` this way, so the core never imports
#: it.  With no sub-command, ``gaitlab`` runs :data:`DEFAULT_COMMAND` when installed.
ENTRY_POINT_GROUP = "gaitlab.commands"
DEFAULT_COMMAND = "gui"


def _load_commands() -> list:
    mods = []
    for name in COMMAND_MODULES:
        try:
            mods.append(importlib.import_module(f"gaitlab.cli.commands.{name}"))
        except ModuleNotFoundError as exc:
            # A command whose module is not part of this build is simply not offered.
            if exc.name != f"gaitlab.cli.commands.{name}":
                raise
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        mods.append(ep.load())
    return mods


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gaitlab",
        description="Dynamics-based analysis and synthesis of human locomotion.",
    )
    parser.add_argument("--version", action="version", version=f"gaitlab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    parser.set_defaults(_commands=[])
    for mod in _load_commands():
        parser.get_default("_commands").append(mod.NAME)
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        if DEFAULT_COMMAND in args._commands:
            args = parser.parse_args([DEFAULT_COMMAND])
        else:
            parser.print_help()
            return 2
    return run_command(args._run, args)


def run_command(run, args) -> int:
    """``run(args)`` as a command: its exit status, and every error a user can provoke
    (a :class:`~gaitlab.errors.GaitlabError`, cancel, Ctrl-C) as one line on standard
    error with status 1 or 130 instead of a traceback.  The desktop app's own entry point
    uses it too."""
    try:
        return int(run(args) or 0)
    except JobCancelled:
        print("gaitlab: cancelled", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("gaitlab: interrupted", file=sys.stderr)
        return 130
    except GaitlabError as exc:
        print(f"gaitlab: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
