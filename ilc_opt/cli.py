"""The ``ilc-opt`` command.

Sub-commands are plugged in through the entry-point group
``ilc_opt.commands``: each entry point names a :class:`Command`. The studies
register theirs in ``pyproject.toml``, so this module never imports the
studies or the concrete models, and a user's package can add commands too.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points

from .errors import ILCError

__all__ = ["Command", "main"]

GROUP = "ilc_opt.commands"


@dataclass(frozen=True)
class Command:
    """A sub-command of ``ilc-opt``.

    Attributes
    ----------
    help : str
        One line shown by ``ilc-opt --help``.
    add_arguments : callable
        ``add_arguments(parser)`` adds the sub-command's options.
    run : callable
        ``run(args) -> int`` does the work and returns the exit code.
    """

    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


def _commands() -> dict[str, Command]:
    found = {}
    for ep in sorted(entry_points(group=GROUP), key=lambda e: e.name):
        command = ep.load()
        if not isinstance(command, Command):
            raise TypeError(f"entry point {ep.name} = {ep.value} is not an ilc_opt.cli.Command")
        found[ep.name] = command
    return found


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ilc-opt`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    An :class:`~ilc_opt.ILCError` is reported as one line on stderr with exit
    code 2, without a traceback.
    """
    parser = argparse.ArgumentParser(
        prog="ilc-opt", description="Optimisation-centric iterative learning control."
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    commands = _commands()
    for name, command in commands.items():
        p = sub.add_parser(name, help=command.help, description=command.help)
        command.add_arguments(p)
    args = parser.parse_args(argv)
    try:
        return int(commands[args.command].run(args) or 0)
    except ILCError as exc:
        print(f"ilc-opt {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    # ``python -m ilc_opt.cli`` runs this file as ``__main__``, whose Command class is not
    # the ``ilc_opt.cli.Command`` the plugged-in commands are instances of: use the module.
    from ilc_opt.cli import main as _main

    sys.exit(_main())
