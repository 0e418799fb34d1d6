"""The ``studio`` command. With no arguments it opens the GUI; subcommands are the CLI.

Each subcommand lives in its own module of this package exposing ``register(subparsers)``, which
adds its parser and sets ``func`` (called with the parsed ``args``, returning an exit code).
Add a module name to ``_SUBCOMMANDS`` to make it reachable.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from studio import __version__

# Order = order in ``studio --help``.
_SUBCOMMANDS = ["gui", "run", "chromophores", "skin", "filters", "calibrate", "sync", "reconstruct", "perfcap", "export",
                "rig", "synth", "demo"]


class CliError(Exception):
    """A user-facing error: printed as ``studio: error: <message>`` with exit code 2."""


def open_session_arg(path) -> "Path":
    """The session folder a user meant by ``path`` (the folder, its session.json, or the
    ``session`` inside a ``studio synth --out`` folder — said on stderr); CliError otherwise."""
    from pathlib import Path

    from studio.session import Session, SessionError

    try:
        root = Session.locate(path)
    except SessionError as exc:
        raise CliError(str(exc)) from None
    if Path(path).resolve() not in (root.resolve(), (root / "session.json").resolve()):
        print(f"studio: using the session in {root}", file=sys.stderr)
    return root


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="studio",
        description="Six-primary facial capture studio. Run without arguments to open the GUI.",
    )
    parser.add_argument("--version", action="version", version=f"studio {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _SUBCOMMANDS:
        importlib.import_module(f"studio.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        from studio.cli.gui import open_gui

        return open_gui()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        # the reader went away (`studio rig status | head`): not an error of ours; silence the
        # interpreter's flush of stdout at exit, which would raise again
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except CliError as exc:
        print(f"studio {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
