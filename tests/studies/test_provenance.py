"""Every study's results.json says where it came from, and every long study draws a figure."""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
from datetime import UTC, datetime
from pathlib import Path

import pytest

import ilc_opt
from ilc_opt.cli import main
from ilc_opt.studies.provenance import PROVENANCE_KEYS, provenance, write_results

ROOT = Path(__file__).resolve().parents[2]


def test_provenance_records_version_commit_command_settings_and_date(tmp_path):
    args = argparse.Namespace(
        trials=3, out=tmp_path, laws=("a", "b"), command_line=["ilc-opt", "x"]
    )
    doc = provenance(args)
    assert tuple(doc) == PROVENANCE_KEYS
    assert doc["version"] == ilc_opt.__version__
    assert doc["command_line"] == ["ilc-opt", "x"]
    assert doc["settings"] == {"trials": 3, "out": str(tmp_path), "laws": ["a", "b"]}
    age = datetime.now(UTC) - datetime.fromisoformat(doc["date"])
    assert 0 <= age.total_seconds() < 600
    if shutil.which("git") and (ROOT / ".git").exists():
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        assert doc["git_commit"] == head and isinstance(doc["git_dirty"], bool)


def test_write_results_adds_provenance_and_keeps_the_document(tmp_path):
    path = write_results(tmp_path / "new", {"a": 1.5})
    doc = json.loads(path.read_text())
    assert doc["a"] == 1.5 and set(doc["provenance"]) == set(PROVENANCE_KEYS)
    assert doc["provenance"]["settings"] is None  # called from Python, not a command


@pytest.fixture(scope="module")
def relinearize_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("relin")
    argv = ["relinearize", "--amplitudes", "10", "--trials", "2", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    return out


def test_relinearize_writes_a_figure_and_its_provenance(relinearize_out):
    assert (relinearize_out / "convergence.png").stat().st_size > 5000
    doc = json.loads((relinearize_out / "results.json").read_text())
    prov = doc["provenance"]
    assert prov["command_line"][:2] == ["ilc-opt", "relinearize"]
    assert prov["settings"]["trials"] == 2 and prov["settings"]["quiet"] is True
    assert set(doc) == {"10", "provenance"}


@pytest.mark.parametrize(
    ("command", "argv"),
    [
        ("rotor-limits", ["--trials", "2"]),
        ("custom-cost", ["--trials", "2"]),
    ],
)
def test_the_other_studies_write_figures_and_provenance(command, argv, tmp_path):
    out = tmp_path / command
    assert main([command, *argv, "--out", str(out)]) == 0
    assert [p for p in out.glob("*.png") if p.stat().st_size > 5000]
    prov = json.loads((out / "results.json").read_text())["provenance"]
    assert prov["command_line"][1] == command and prov["settings"]["trials"] == 2
