"""The ``ilc-opt`` command itself: deprecated names of renamed sub-commands."""

from __future__ import annotations

import argparse
from importlib.metadata import entry_points

from ilc_opt.cli import GROUP, Command, deprecated


def test_a_deprecated_name_says_so_on_stderr_and_runs_the_new_command(capsys):
    calls = []

    def add(parser):
        parser.add_argument("--x", type=int)

    new = Command(help="the new one", add_arguments=add, run=lambda a: calls.append(a.x) or 7)
    old = deprecated(new, "benchmark")
    assert "deprecated" in old.help and "`benchmark`" in old.help
    parser = argparse.ArgumentParser()
    old.add_arguments(parser)
    args = parser.parse_args(["--x", "3"])
    args.command = "bench"
    assert old.run(args) == 7 and calls == [3]
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("ilc-opt bench: deprecated name of `ilc-opt benchmark`")


def test_the_old_benchmark_names_are_the_new_commands_marked_deprecated():
    plugged = {ep.name: ep for ep in entry_points(group=GROUP)}
    for old, new in (("bench", "benchmark"), ("bench-qp", "benchmark-qp")):
        was, now = plugged[old].load(), plugged[new].load()
        assert was.add_arguments is now.add_arguments, old
        assert "deprecated" in was.help and "deprecated" not in now.help, old
