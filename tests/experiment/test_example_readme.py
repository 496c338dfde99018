"""The example experiment's README run as written: its commands write nothing into the repo."""

from __future__ import annotations

import hashlib
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = Path("studies") / "example_experiment"


def documented_commands() -> list[str]:
    """The shell lines of the README's block that runs the example (the one with ``init``)."""
    text = (ROOT / EXAMPLE / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```sh\n(.*?)```", text, flags=re.S)
    (block,) = [b for b in blocks if "ilc-opt init" in b]
    return [line for line in block.splitlines() if line.strip()]


def snapshot(folder: Path) -> dict[str, str]:
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_the_readme_says_how_to_reach_the_commands():
    text = (ROOT / EXAMPLE / "README.md").read_text(encoding="utf-8")
    assert "source .venv/bin/activate" in text and ".venv/bin/ilc-opt" in text
    top = (ROOT / "README.md").read_text(encoding="utf-8").split("## Update laws")[0]
    assert "source .venv/bin/activate" in top and ".venv/bin/ilc-opt" in top


def test_the_documented_commands_write_nothing_into_the_repository(tmp_path):
    """The commands as the README gives them, from a copy of the repository's layout: the
    example folder is left byte for byte as it was, and all they write is in the scratch
    folder (``/tmp`` in the README). ``--steps 5`` runs one round here, to save time."""
    repo, scratch = tmp_path / "repo", tmp_path / "scratch"
    shutil.copytree(ROOT / EXAMPLE, repo / EXAMPLE)
    scratch.mkdir()
    before = snapshot(repo)
    script = Path(sys.executable).with_name("ilc-opt")
    ilc_opt = [str(script)] if script.exists() else [sys.executable, "-m", "ilc_opt.cli"]
    env: dict[str, str] = {}
    # as a user runs them: Python writes bytecode beside an imported module unless told not to
    user = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    ran = []
    for line in documented_commands():
        words = shlex.split(line.replace("/tmp/", f"{scratch}/"), comments=True)
        if not words:
            continue
        if "=" in words[0] and len(words) == 1:  # EX=studies/example_experiment
            key, value = words[0].split("=", 1)
            env[key] = value
            continue
        words = [re.sub(r"\$(\w+)", lambda m: env[m.group(1)], w) for w in words]
        words = ["1" if w == "5" and words[i - 1] == "--steps" else w for i, w in enumerate(words)]
        if words[0] == "ilc-opt":
            words = [*ilc_opt, *words[1:]]
        elif words[0] == "python":
            words = [sys.executable, *words[1:]]
        done = subprocess.run(
            words, cwd=repo, env=user, capture_output=True, text=True, timeout=600
        )
        assert done.returncode == 0, (line, done.stdout[-2000:], done.stderr[-2000:])
        ran.append(words[1] if words[0] != sys.executable else Path(words[1]).name)
    assert ran.count("step") == 2 and "export" in ran and "fake_rig.py" in ran
    assert snapshot(repo) == before  # no log, no __pycache__, no figure beside the example
    made = {p.name for p in scratch.iterdir()}
    assert made == {"hb", "hb-measured.csv", "hb-history.npz"}
    history = np.load(scratch / "hb-history.npz", allow_pickle=False)
    assert history["errors"].shape[0] == 3  # trials 1 and 2, and the round of --steps
