"""The ``ilc-opt`` command.

Sub-commands are plugged in through the entry-point group
``ilc_opt.commands``: each entry point names a :class:`Command`. The studies
register theirs in ``pyproject.toml``, so this module never imports the
studies or the concrete models, and a user's package can add commands too.
``ilc-opt --help`` lists them by group (:data:`COMMAND_GROUPS`) from the
entry points' names alone: it imports none of them.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:  # pragma: no cover
    import argparse
    from importlib.metadata import EntryPoint

__all__ = ["Command", "add_quiet", "main", "say"]

GROUP = "ilc_opt.commands"

#: The commands ilc-opt plugs in, by group, in the order ``ilc-opt --help`` lists
#: them, each with its one line of help (the same as its :class:`Command`'s ``help``,
#: which a test holds it to): listing them so imports none of them. A command another
#: package plugs in is listed under "other commands", with the package it comes from.
COMMAND_GROUPS: dict[str, dict[str, str]] = {
    "studies (the Hummingbird bench of the paper; tables, figures and results.json)": {
        "paper": "reproduce the paper's study (PID vs gradient ILC on the Hummingbird bench)",
        "compare": "compare every update law on the Hummingbird bench of the paper study",
        "rotor-limits": "rotor saturation against the rotor-limited QP laws on the paper's step",
        "custom-cost": "a custom ILC cost (smooth feedforward) against norm-optimal ILC on the "
        "Hummingbird",
        "relinearize": "hover model against relinearisation along the last trial, at large angles",
        "robustness": "the laws under noise, disturbances, reset errors, model mismatch and "
        "actuator lag",
    },
    "rig workflow (one trial at a time on a real rig: docs/tutorials/real_rig.md)": {
        "init": "create an experiment from a TOML file and write the first input",
        "step": "record the log of the latest trial on the rig and write the next input (exit 3: "
        "the divergence guard stopped the experiment)",
        "status": "print an experiment's trial table (--figure: and write its convergence figure)",
        "export": "write an experiment's whole history as one History file",
    },
    "benchmarks (ours against dense lifted baselines, side by side)": {
        "benchmark": "time the update laws and the nonlinear trial against dense lifted baselines",
        "benchmark-qp": "the QP backends of the constrained laws: do they solve, are failures "
        "typed, how fast",
    },
}


class Command(NamedTuple):
    """A sub-command of ``ilc-opt`` (a named tuple: cheap to import, as ``ilc-opt`` starts).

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

    Bars are drawn only on a terminal or in a notebook anyway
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


class _Unprinted(io.TextIOBase):
    """stdout once it failed (full disk, closed): discards, and keeps why and what was lost."""

    def __init__(self, reason: str, first: str) -> None:
        super().__init__()
        self.reason, self.first = reason, first

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        return len(text)


def _redirect(fd: int) -> None:
    """Point the file descriptor ``fd`` at the null device (what is still buffered goes there)."""
    devnull = os.open(os.devnull, os.O_RDWR)
    try:
        if devnull != fd:
            os.dup2(devnull, fd)
    finally:
        if devnull != fd:
            os.close(devnull)


def _silence_stdout() -> None:
    """Point stdout at the null device: the reader went away (``| head -1``)."""
    try:
        _redirect(sys.stdout.fileno())
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):  # captured, or None
        sys.stdout = open(os.devnull, "w", encoding="utf-8")


def _give_up(stream: object) -> None:
    """Point a failed stream's file descriptor at the null device: what it still buffers
    must not fail again when Python flushes it at exit (that would make the exit code 120)."""
    with contextlib.suppress(OSError, ValueError, AttributeError, io.UnsupportedOperation):
        _redirect(stream.fileno())  # type: ignore[attr-defined]


def _stdout_failed(exc: BaseException | str, first: str) -> None:
    """stdout cannot be written: discard it from now on, keep why for :func:`main`."""
    if isinstance(sys.stdout, _Unprinted):
        return
    _give_up(sys.stdout)
    reason = exc if isinstance(exc, str) else (exc.strerror or type(exc).__name__)
    sys.stdout = _Unprinted(" ".join(str(reason).split()), first)


def _tell(line: str) -> None:
    """``line`` on stderr; a stderr that cannot be written (full, closed) is given up, silently."""
    if sys.stderr is None:  # started with stderr closed (print would take stdout)
        return
    try:
        print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError, AttributeError):
        _give_up(sys.stderr)
        sys.stderr = _Unprinted("stderr failed", line)


def say(*lines: str) -> None:
    """Print ``lines`` on stdout at once; a stdout that fails never fails the command.

    A command whose work is done (a committed step) reports with this, so its
    exit code stays its own: a reader that went away (``ilc-opt step ... |
    head -1``) silences the lines; a full disk or a closed stdout discards
    them, and :func:`main` says so on stderr in one line with the first of them.

    Parameters
    ----------
    *lines : str
        The lines.
    """
    if isinstance(sys.stdout, _Unprinted):
        return
    if sys.stdout is None:  # started with stdout closed (``>&-``)
        _stdout_failed("closed", lines[0] if lines else "")
        return
    try:
        for line in lines:
            print(line, flush=True)
    except BrokenPipeError:
        _silence_stdout()
    except (OSError, ValueError) as exc:  # ValueError: a closed file
        _stdout_failed(exc, lines[0] if lines else "")


def _open_standard_fds() -> None:
    """Give closed standard file descriptors (``>&-``) the null device.

    Otherwise the next file opened (a lock, a store file being written) would
    get descriptor 1 or 2, and anything printed at the C level would land in it.
    """
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            _redirect(fd)


def _parser_class():
    """``argparse.ArgumentParser`` whose usage errors are one line (exit code 2)."""
    import argparse

    class Parser(argparse.ArgumentParser):
        def error(self, message: str):
            _tell(f"{self.prog}: error: {' '.join(message.split())} (see `{self.prog} --help`)")
            raise SystemExit(2)

    return Parser


def _prog(name: str) -> str:
    return f"ilc-opt {name}" if name else "ilc-opt"


def _listing(found: dict[str, EntryPoint]) -> str:
    """The commands of ``found`` by group (:data:`COMMAND_GROUPS`), for ``ilc-opt --help``."""
    import textwrap

    known = {name for group in COMMAND_GROUPS.values() for name in group}
    groups = {
        title: {name: text for name, text in group.items() if name in found}
        for title, group in COMMAND_GROUPS.items()
    }
    others = {}
    for name in sorted(set(found) - known):
        dist = found[name].dist
        where = f"from {dist.name}" if dist is not None else found[name].value
        others[name] = f"({where}; see `ilc-opt {name} --help`)"
    groups["other commands"] = others
    width = max(len(name) for name in found) + 4 if found else 4
    lines = []
    for title, group in groups.items():
        if not group:
            continue
        lines += ["", f"{title}:"]
        for name, text in group.items():
            wrapped = textwrap.wrap(text, 78 - width) or [""]
            lines.append(f"  {name:<{width - 2}}{wrapped[0]}")
            lines += [" " * width + more for more in wrapped[1:]]
    return "\n".join(lines[1:])


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ilc-opt`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    Only the sub-command asked for is imported (all of them for the help), so
    a command starts in a few tens of milliseconds. The exit codes: 0 when
    the command did its work (a step: the trial is recorded; if stdout cannot
    be written, one line on stderr says so); 2 when it refused (an
    :class:`~ilc_opt.ILCError` or an ``OSError``, a bad argument: one line
    on stderr, nothing changed); 130 on Ctrl-C, with one line saying what
    the command left (a step: whether its trial was recorded); 141 when
    stdout's reader went away before the command finished. Never a
    traceback for any of these, whenever they happen. Run as the program
    (``argv`` None), Ctrl-C is ignored once the command has returned, so that
    Python's shutdown cannot turn a finished command into a killed one.
    """
    program, argv = argv is None, list(sys.argv[1:] if argv is None else argv)
    name, started = argv[0] if argv and not argv[0].startswith("-") else "", False
    try:
        _open_standard_fds()
        import argparse
        from importlib.metadata import entry_points

        found = {ep.name: ep for ep in entry_points(group=GROUP)}
        # Only the command asked for is imported; the listing of --help needs none.
        commands = {argv[0]: _load(found[argv[0]])} if argv and argv[0] in found else {}
        parser = _parser_class()(
            prog="ilc-opt",
            description="Optimisation-centric iterative learning control.",
            epilog=_listing(found),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        from ilc_opt._version import __version__

        parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
        sub = parser.add_subparsers(
            dest="command", metavar="COMMAND", required=True, help="one of those below"
        )
        for key in sorted(found):  # no help= here: the epilog lists them, by group
            if key in commands:
                p = sub.add_parser(key, description=commands[key].help)
                commands[key].add_arguments(p)
            else:
                sub.add_parser(key)
        args = parser.parse_args(argv)
        args.command_line = ["ilc-opt", *argv]  # as typed: the studies record it (provenance)
        name, started = args.command, True
        code = int(commands[name].run(args) or 0)
        if program:  # done: a Ctrl-C while Python shuts down (seconds, after CasADi) is moot
            import signal

            signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            if sys.stdout is not None:
                sys.stdout.flush()
        except BrokenPipeError:
            _silence_stdout()
        except (OSError, ValueError) as exc:
            _stdout_failed(exc, "")
        if isinstance(sys.stdout, _Unprinted):
            lost = f": {sys.stdout.first}" if sys.stdout.first else ""
            _tell(
                f"ilc-opt {name}: done (exit code {code}), but stdout could not be written "
                f"({sys.stdout.reason}); its report was lost{lost}"
            )
        return code
    except BrokenPipeError:
        _silence_stdout()
        return 141
    except KeyboardInterrupt as exc:
        state = (
            f"; {exc}" if str(exc) else "" if started else "; it had not started, nothing changed"
        )
        _tell(f"{_prog(name)}: interrupted (Ctrl-C){state}")
        return 130
    except Exception as exc:
        from ilc_opt.errors import ILCError

        if not isinstance(exc, ILCError | OSError):
            raise
        from ilc_opt._imports import one_line

        _tell(f"{_prog(name)}: error: {one_line(exc, 2000)}")
        return 2


if __name__ == "__main__":  # pragma: no cover
    # ``python -m ilc_opt.cli`` runs this file as ``__main__``, whose Command class is not
    # the ``ilc_opt.cli.Command`` the plugged-in commands are instances of: use the module.
    from ilc_opt.cli import main as _main

    sys.exit(_main())
