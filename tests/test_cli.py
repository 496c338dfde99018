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


def test_help_lists_the_commands_by_group_with_their_own_help_lines(capsys):
    from ilc_opt.cli import COMMAND_GROUPS

    listed = {name: text for group in COMMAND_GROUPS.values() for name, text in group.items()}
    assert set(listed) == set(declared())  # every command ilc-opt plugs in has its group
    for ep in entry_points(group=GROUP):  # the static table says what each Command says
        assert listed[ep.name] == ep.load().help, ep.name
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    titles = list(COMMAND_GROUPS)
    starts = [out.index(f"\n{title}:\n") for title in titles]
    assert starts == sorted(starts)  # studies, rig workflow, benchmarks, in that order
    bounds = [*starts, len(out)]
    for k, group in enumerate(COMMAND_GROUPS.values()):
        section = out[bounds[k] : bounds[k + 1]]
        for name in group:
            assert f"\n  {name} " in section, (name, titles[k])


def test_help_imports_no_command():
    """``ilc-opt --help`` reads the entry points' names only: no study, model or rig code."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from ilc_opt.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "print([m for m in sys.modules if m.startswith(('ilc_opt.studies', 'ilc_opt.models',"
        " 'ilc_opt.experiment', 'ilc_opt.laws', 'casadi'))])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_a_command_of_another_package_is_listed_apart():
    from importlib.metadata import EntryPoint

    from ilc_opt.cli import _listing

    found = {ep.name: ep for ep in entry_points(group=GROUP)}
    found["my-sweep"] = EntryPoint("my-sweep", "mylab.cli:SWEEP", GROUP)
    text = _listing(found)
    assert text.index("benchmarks") < text.index("other commands:") < text.index("my-sweep")
    assert "mylab.cli:SWEEP; see `ilc-opt my-sweep --help`" in text
