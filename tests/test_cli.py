"""The ``ilc-opt`` command itself: every plugged sub-command loads and is listed."""

from __future__ import annotations

import tomllib
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from ilc_opt.cli import GROUP, Command, main

ROOT = Path(__file__).resolve().parents[1]


def declared() -> dict[str, str]:
    """The sub-commands ``pyproject.toml`` plugs in, read from the file itself."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    return meta["project"]["entry-points"][GROUP]


def test_the_installed_commands_are_the_declared_ones():
    installed = {ep.name: ep.value for ep in entry_points(group=GROUP)}
    assert installed == declared()


@pytest.mark.parametrize("name", sorted(declared()))
def test_every_command_loads_with_a_help_line_and_is_listed(name, capsys):
    (ep,) = [ep for ep in entry_points(group=GROUP) if ep.name == name]
    command = ep.load()
    assert isinstance(command, Command) and command.help.strip()
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    assert name in capsys.readouterr().out
