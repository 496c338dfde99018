"""The code an experiment runs is the code whose digest it checked (issue 21, points 8 and 9).

A step refuses a user module whose source changed since ``init`` (by its
SHA-256); these tests make sure nothing else runs in its place: not a stale
``__pycache__`` file whose header matches the source, not a callable from
outside the experiment's folder named in an edited ``config.json``.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import marshal
import os
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
from test_experiment import DT, ROOT, Bench, cli, one_error_line, snapshot
from test_experiment_safety import seal

WHICH = 'def which():\n    return "{text}"\n'


def plant_stale_bytecode(source: Path, code: str) -> Path:
    """Write ``code`` compiled as ``source``'s cached bytecode, its header matching the file.

    The header is what CPython checks before it runs a cached file instead of
    the source: the magic number, flags 0 (timestamp-checked), the source's
    modification time and size.
    """
    cached = Path(importlib.util.cache_from_source(str(source)))
    cached.parent.mkdir(exist_ok=True)
    st = source.stat()
    header = importlib.util.MAGIC_NUMBER + (0).to_bytes(4, "little")
    header += (int(st.st_mtime) & 0xFFFFFFFF).to_bytes(4, "little")
    header += (st.st_size & 0xFFFFFFFF).to_bytes(4, "little")
    cached.write_bytes(header + marshal.dumps(compile(code, str(source), "exec")))
    return cached


def python(code: str, cwd: Path) -> subprocess.CompletedProcess:
    """``code`` run by a new interpreter (nothing imported yet, as in every ``ilc-opt step``)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize("package", [False, True], ids=["module", "package_submodule"])
def test_stale_bytecode_is_not_run_in_place_of_the_source(tmp_path, package):
    name = f"trust_rig_{uuid.uuid4().hex[:10]}"
    folder = tmp_path / "rig"
    source = folder / name / "models.py" if package else folder / f"{name}.py"
    source.parent.mkdir(parents=True, exist_ok=True)
    module = f"{name}.models" if package else name
    if package:
        (folder / name / "__init__.py").write_text("")
    source.write_text(WHICH.format(text="source"))
    plant_stale_bytecode(source, WHICH.format(text="stale"))
    # the planted file is one CPython's own import runs: the test can fail
    plain = f"import sys; sys.path.insert(0, {str(folder)!r}); import {module}; "
    done = python(plain + f"print({module}.which())", tmp_path)
    assert done.stdout == "stale\n", done.stderr
    ours = (
        f"from ilc_opt._imports import import_object; "
        f"print(import_object('{module}:which', 'factory', {str(folder)!r})())"
    )
    done = python(ours, folder)  # the folder is the working directory too, as in a step
    assert done.stdout == "source\n", done.stderr


def test_a_step_runs_the_checked_source_not_stale_bytecode(tmp_path):
    """The measured fault: a stale ``.pyc`` with another model ran while the digest passed."""
    bench = Bench(tmp_path)
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    source = tmp_path / f"{bench.module}.py"
    other = source.read_text().replace("scale=1.0", "scale=2.0")
    cached = plant_stale_bytecode(source, other)
    log = bench.trial("m1.csv")
    done = subprocess.run(
        [sys.executable, "-m", "ilc_opt.cli", "step", str(bench.exp), str(log)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "returns another model" not in done.stderr
    assert cached.exists()  # still there: it was not read, not replaced


# -- 9: where a factory may come from ----------------------------------------------------
@pytest.fixture
def bench(tmp_path) -> Bench:
    return Bench(tmp_path)


def edit_config(bench: Bench, **changes) -> None:
    """Change ``config.json``'s configuration and recompute every digest, as a tool would."""
    config, state_path = bench.exp / "config.json", bench.exp / "state.json"
    meta = json.loads(config.read_text())
    meta["config"].update(changes)
    config.write_text(json.dumps(meta))
    state = json.loads(state_path.read_text())
    state["files"]["config.json"] = hashlib.sha256(config.read_bytes()).hexdigest()
    state_path.write_text(json.dumps(seal(state)))


@pytest.mark.parametrize("packages", [None, ["os"], ["posix"]], ids=["none", "os", "posix"])
def test_an_edited_config_cannot_run_a_standard_library_callable(bench, capsys, packages):
    """The measured fault: ``factory = "os:system"`` with a recomputed digest ran."""
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    marker = bench.folder / "ran"
    changes = {"factory": "os:system", "kwargs": {"command": f"touch {marker}"}}
    edit_config(bench, **changes, **({} if packages is None else {"packages": packages}))
    before = snapshot(bench.exp)
    capsys.readouterr()
    assert cli("step", bench.exp, bench.trial("m1.csv")) == 2
    err = one_error_line(capsys)
    assert not marker.exists(), "os.system ran"
    assert "[model] factory: 'os:system'" in err and str(bench.folder) in err, err
    assert snapshot(bench.exp) == before


def test_init_refuses_a_factory_from_outside_the_folder(bench, capsys):
    cases = (
        ('factory = "os:system"', "'os:system' is defined in module"),
        # reached through the user's module, defined elsewhere: numpy.zeros
        (f'factory = "{bench.module}:np.zeros"', "defined in module 'numpy'"),
    )
    for model, needle in cases:
        bench.write(model=model)
        assert cli("init", bench.exp, "--config", bench.toml) == 2
        err = one_error_line(capsys)
        assert needle in err and "expected a callable defined in a module of" in err, err
        assert not bench.exp.exists()


def test_a_package_named_at_init_may_hold_the_factory(bench, tmp_path_factory, monkeypatch, capsys):
    """An installed package (here: a folder on ``sys.path``) the user named in ``packages``."""
    site = tmp_path_factory.mktemp("site")
    name = f"trust_pkg_{uuid.uuid4().hex[:10]}"
    (site / name).mkdir()
    (site / name / "__init__.py").write_text(f"from {bench.module} import model\n")
    (site / name / "rigs.py").write_text(
        "from . import model\n\n\ndef rig(dt):\n    return model(dt=dt)\n"
    )
    monkeypatch.syspath_prepend(str(site))
    model = f'factory = "{name}.rigs:rig"\nkwargs = {{ dt = {DT} }}\n'
    bench.write(model=model)
    assert cli("init", bench.exp, "--config", bench.toml) == 2
    assert "no installed package is named in packages" in one_error_line(capsys)
    bench.write(model=model, top=f'packages = ["{name}"]')
    assert cli("init", bench.exp, "--config", bench.toml) == 0
    assert cli("step", bench.exp, bench.trial("m1.csv")) == 0
    saved = json.loads((bench.exp / "config.json").read_text())["config"]
    assert saved["packages"] == [name]


@pytest.mark.parametrize(
    ("packages", "needle"),
    [
        ('["os"]', "'os' is a module of the standard library"),
        ('["no_such_package_x"]', "'no_such_package_x' is not installed"),
        ('["a.b"]', "expected the name of an installed package"),
        ('"numpy"', "expected an array of package names"),
    ],
)
def test_packages_must_be_installed_non_standard_ones(bench, capsys, packages, needle):
    bench.write(top=f"packages = {packages}")
    assert cli("init", bench.exp, "--config", bench.toml) == 2
    err = one_error_line(capsys)
    assert "packages" in err and needle in err, err
