"""The ``ilc-opt`` command.

Sub-commands are plugged in through the entry-point group
``ilc_opt.commands``: each entry point names a :class:`Command`. The studies
register theirs in ``pyproject.toml``, so this module never imports the
studies or the concrete models, and a user's package can add commands too.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points

from ilc_opt.errors import ILCError

__all__ = ["Command", "add_quiet", "main", "say"]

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


def add_quiet(parser: argparse.ArgumentParser) -> None:
    """Add ``-q/--quiet`` to a long command: no progress bars (``args.quiet``).

    Bars go to stderr and only to a terminal anyway
    (:func:`~ilc_opt.progress.progress_bar`); ``--quiet`` turns them off there too.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The sub-command's parser.
    """
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars on stderr")


def _load(ep: EntryPoint) -> Command:
    command = ep.load()
    if not isinstance(command, Command):
        raise TypeError(f"entry point {ep.name} = {ep.value} is not an ilc_opt.cli.Command")
    return command


def _silence_stdout() -> None:
    """Point stdout at the null device: the reader went away (``| head -1``)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # no file descriptor (captured): drop the stream
        sys.stdout = open(os.devnull, "w", encoding="utf-8")
    finally:
        os.close(devnull)


def say(*lines: str) -> None:
    """Print ``lines`` on stdout at once; a reader that went away silences them, never fails.

    A command whose work is done (a committed step) reports with this, so
    ``ilc-opt step ... | head -1`` exits with the step's own exit code.

    Parameters
    ----------
    *lines : str
        The lines.
    """
    try:
        for line in lines:
            print(line, flush=True)
    except BrokenPipeError:
        _silence_stdout()


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ilc-opt`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    Only the sub-command asked for is imported (all of them for the help), so
    a command starts in a few tens of milliseconds. An
    :class:`~ilc_opt.ILCError` or an ``OSError`` is reported as one line on
    stderr with exit code 2, without a traceback; Ctrl-C as one line (what
    the command says about its state) with exit code 130; a closed stdout
    (``| head``) ends the command quietly with exit code 141.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    found = {ep.name: ep for ep in entry_points(group=GROUP)}
    if argv and argv[0] in found:
        commands = {argv[0]: _load(found[argv[0]])}
    else:
        commands = {name: _load(found[name]) for name in sorted(found)}
    parser = argparse.ArgumentParser(
        prog="ilc-opt", description="Optimisation-centric iterative learning control."
    )
    from ilc_opt._version import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, command in commands.items():
        p = sub.add_parser(name, help=command.help, description=command.help)
        command.add_arguments(p)
    args = parser.parse_args(argv)
    args.command_line = ["ilc-opt", *argv]  # as typed: the studies record it (provenance)
    name = args.command
    try:
        code = int(commands[name].run(args) or 0)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        _silence_stdout()
        return 141
    except KeyboardInterrupt as exc:
        state = f"; {exc}" if str(exc) else ""
        print(f"ilc-opt {name}: interrupted (Ctrl-C){state}", file=sys.stderr)
        return 130
    except (ILCError, OSError) as exc:
        from ilc_opt._imports import one_line

        print(f"ilc-opt {name}: error: {one_line(exc, 2000)}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    # ``python -m ilc_opt.cli`` runs this file as ``__main__``, whose Command class is not
    # the ``ilc_opt.cli.Command`` the plugged-in commands are instances of: use the module.
    from ilc_opt.cli import main as _main

    sys.exit(_main())
