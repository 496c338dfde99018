"""Meta-tests of the plant contract: no plant is asked with getattr/hasattr, every plant is a Plant.

A caller reads a plant's traits directly (the :class:`~ilc_opt.Plant` base
holds every default); only :func:`~ilc_opt.as_plant` asks a user's object
what it has, and there the object is not yet a plant (``obj``).
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import numpy as np
import pytest

from ilc_opt import closed_loop_ilc
from ilc_opt.plants.base import Plant

ROOT = Path(__file__).resolve().parents[2]
#: Source folders and the package each is installed as.
SOURCES = {"ilc_opt": "ilc_opt", "models": "ilc_opt.models", "studies": "ilc_opt.studies"}


def plant_probes(source: str) -> list[tuple[int, str]]:
    """``(line, call)`` of each ``getattr``/``hasattr`` whose first argument names a plant.

    A first argument names a plant when the last name in it (``plant``,
    ``self.plant``, ``setup.base_plant``) contains ``plant``.
    """
    found = []
    for node in ast.walk(ast.parse(source)):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)):
            continue
        if node.func.id not in ("getattr", "hasattr") or not node.args:
            continue
        first = node.args[0]
        name = first.attr if isinstance(first, ast.Attribute) else getattr(first, "id", "")
        if "plant" in name.lower():
            found.append((node.lineno, ast.unparse(node)))
    return found


def test_the_scanner_finds_a_plant_asked_for_a_trait():
    source = (
        "def f(plant, law, obj):\n"
        "    a = getattr(plant, 'dt', None)\n"
        "    b = hasattr(self.plant, 'run')\n"
        "    c = getattr(law, 'name', '?')\n"
        "    d = getattr(obj, 'n_inputs', None)\n"
        "    e = getattr(setup.base_plant, 'x0')\n"
    )
    assert [line for line, _ in plant_probes(source)] == [2, 3, 6]


def test_no_getattr_or_hasattr_on_a_plant_in_the_toolkit():
    found = [
        f"{path.relative_to(ROOT)}:{line}: {call}"
        for path in sorted((ROOT / "ilc_opt").rglob("*.py"))
        for line, call in plant_probes(path.read_text(encoding="utf-8"))
    ]
    assert not found, "ask the Plant base instead:\n" + "\n".join(found)


def plant_classes() -> list[tuple[str, str]]:
    """``(module, class)`` of every class named ``*Plant`` in the toolkit, models and studies."""
    found = []
    for folder, package in SOURCES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            parts = parts[:-1] if parts[-1] == "__init__" else parts
            module = ".".join((package, *parts))
            found += [
                (module, node.name)
                for node in ast.walk(tree)
                if isinstance(node, ast.ClassDef) and node.name.endswith("Plant")
            ]
    return found


def test_the_plant_classes_are_found():
    names = {name for _, name in plant_classes()}
    assert {"Plant", "SimulatedPlant", "LinearPlant", "PerturbedPlant"} <= names


@pytest.mark.parametrize(("module", "name"), plant_classes())
def test_every_plant_class_subclasses_plant(module, name):
    cls = getattr(importlib.import_module(module), name)
    assert issubclass(cls, Plant), f"{module}.{name} is not a Plant"


def test_the_plants_the_models_build_are_plants(make_model):
    """The example rig's plant, a study's, is checked in tests/studies/."""
    from ilc_opt.models.double_mass_servo import ilc_plant

    model = make_model(n=2, m=1, p=1)
    controller = make_model(n=1, m=1, p=1, relative_degree=0)
    loop = closed_loop_ilc(model, controller, np.zeros((1, 10)))
    for plant in (ilc_plant()[0], loop.plant()):
        assert isinstance(plant, Plant), type(plant).__name__
