"""A battery of bad calls across the public API, generated from the signatures.

For every public callable of ``ilc_opt.__all__`` that a user builds, one
valid call is written down (:data:`VALID`); from it, every parameter of the
callable's signature gets the bad values of its kind (the kind is that of
the valid value: a number, an integer, a text, an array, a model, a
callable, a flag, any object), one at a time. Each call must raise an
:class:`~ilc_opt.ILCError` whose message says what was expected, or be
listed in :data:`HANDLED` as valid input with what it gives. Nothing else
passes: a foreign exception fails, and so does a call that silently accepts
a value that is in neither list. The cases measured by hand on the library
are added too (:data:`EXTRA`).
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import ilc_opt as ilc

N = 8
MODEL = ilc.LinearModel([[0.5, 0.1], [0.0, 0.4]], [[1.0], [0.5]], [[1.0, 0.0]], dt=0.1)
CONTINUOUS = ilc.LinearModel([[-1.0]], [[1.0]], [[1.0]])
REF = np.ones((1, N))


def _csv(tmp: Path) -> Path:
    path = tmp / "signals.csv"
    ilc.write_signals(path, np.ones((1, N)), ["y"], dt=0.1)
    return path


def _history() -> dict[str, Any]:
    zeros = np.zeros((2, 1, N))
    return {"inputs": zeros, "outputs": zeros, "errors": zeros, "reference": np.zeros((1, N))}


READ_SAMPLE = {
    "path": Path("x.csv"),
    "channels": ["y"],
    "samples": N,
    "max_bytes": 10_000,
    "dt": 0.1,
    "first_index": 0,
    "time_tolerance": 0.01,
}

#: One valid call per public name: its keyword arguments (``tmp`` is a fresh folder).
VALID: dict[str, Callable[[Path], dict[str, Any]]] = {
    "Bounds": lambda tmp: {"u_min": -1.0, "u_max": 1.0, "du_max": 0.5, "y_min": -2.0, "y_max": 2.0},
    "ButterworthQ": lambda tmp: {"cutoff": 2.0, "dt": 0.1, "order": 2},
    "ConstrainedNormOptimalILC": lambda tmp: {"model": MODEL, "Q": 1.0, "R": 0.1, "alpha": 1.0},
    "DivergenceGuard": lambda tmp: {"factor": 1.2, "shrink": 0.5, "action": "fallback"},
    "FilterILC": lambda tmp: {"L": 0.5, "lead": 0, "Q": None},
    "GradientILC": lambda tmp: {
        "model": MODEL,
        "beta": 1.0,
        "allow_divergent": False,
        "allow_singular": False,
    },
    "History": lambda tmp: {**_history(), "dt": 0.1, "law": "gradient", "relative_degree": 1},
    "LawWrapper": lambda tmp: {"law": ilc.GradientILC(MODEL)},
    "LiftedOperator": lambda tmp: {"model": MODEL, "N": N, "method": "auto"},
    "LinearModel": lambda tmp: {
        "A": [[0.5]],
        "B": [[1.0]],
        "C": [[1.0]],
        "D": [[0.0]],
        "dt": 0.1,
        "state_names": ["x"],
        "input_names": ["u"],
        "output_names": ["y"],
        "relative_degree": 1,
    },
    "LinearPlant": lambda tmp: {"model": MODEL, "offset": np.zeros((1, N)), "x0": np.zeros(2)},
    "ModelFreeGradientILC": lambda tmp: {"beta": 0.5, "probe_scale": 1.0, "power_iterations": 10},
    "NormOptimalILC": lambda tmp: {
        "model": MODEL,
        "Q": 1.0,
        "R": 0.1,
        "alpha": 1.0,
        "method": "auto",
        "allow_singular": False,
    },
    "OptimalGainGradientILC": lambda tmp: {"model": MODEL, "w": 0.1, "allow_singular": False},
    "PDTypeILC": lambda tmp: {"kp": 0.5, "kd": 0.1, "dt": 0.1},
    "PID": lambda tmp: {"kp": 1.0, "ki": 0.1, "kd": 0.01, "dt": 0.1, "tf": 0.05, "channels": 1},
    "PTypeILC": lambda tmp: {"gain": 0.5},
    "PerturbedPlant": lambda tmp: {
        "base": ilc.LinearPlant(MODEL),
        "x0_std": np.full(2, 0.1),
        "noise_std": 0.01,
        "seed": 0,
    },
    "ProjectedGradientILC": lambda tmp: {
        "model": MODEL,
        "beta": 1.0,
        "bounds": ilc.Bounds(u_max=1.0),
        "allow_divergent": False,
    },
    "QFiltered": lambda tmp: {"law": ilc.GradientILC(MODEL), "cutoff": 2.0, "dt": 0.1, "order": 2},
    "DecayingGain": lambda tmp: {"law": ilc.GradientILC(MODEL), "schedule": 0.5},
    "Harmonic": lambda tmp: {"a": 2.0, "b": 3.0},
    "SignalConstraint": lambda tmp: {
        "signal": "s",
        "model": MODEL,
        "lower": -1.0,
        "upper": 1.0,
        "label": "s",
        "rate": 0.5,
        "rate_of": None,
    },
    "as_plant": lambda tmp: {"obj": ilc.LinearPlant(MODEL)},
    "from_lifted": lambda tmp: {"vector": np.zeros(4), "channels": 2},
    "lifted_matrix": lambda tmp: {"model": MODEL, "N": N},
    "make_law": lambda tmp: {"name": "gradient", "model": MODEL},
    "point_to_point": lambda tmp: {"N": N, "samples": [1, 5], "p": 1, "weight": 2.0},
    "model_inverse": lambda tmp: {"model": MODEL, "gain": 1.0},
    "read_signals": lambda tmp: {**READ_SAMPLE, "path": _csv(tmp)},
    "run_trials": lambda tmp: {
        "plant": ilc.LinearPlant(MODEL),
        "law": ilc.GradientILC(MODEL),
        "reference": REF,
        "trials": 2,
        "u0": np.zeros((1, N)),
        "guard": ilc.DivergenceGuard(),
        "progress": False,
        "callback": lambda k, h: None,
    },
    "to_lifted": lambda tmp: {"signal": np.zeros((1, N))},
    "write_signals": lambda tmp: {
        "path": tmp / "out.csv",
        "signals": np.ones((1, N)),
        "channels": ["y"],
        "dt": 0.1,
        "first_index": 0,
    },
}

#: Public names without a generated battery, and why.
NOT_GENERATED = {
    "ClosedLoopILC": "built by closed_loop_ilc from python-control objects",
    "closed_loop_ilc": "python-control interop: its own tests in tests/plants",
    "closed_loop": "takes a PID and a plant; cases in EXTRA",
    "CustomCostILC": "takes CasADi cost functions; tests/laws/test_custom_cost.py",
    "Experiment": "a store folder; tests/experiment (other developers' part)",
    "Law": "an abstract base class",
    "UpdateLaw": "a protocol",
    "Plant": "an abstract base class",
    "Model": "CasADi symbols; tests/systems/test_model.py",
    "NonlinearPrediction": "needs a simulated plant; tests/qp",
    "RelinearizedLaw": "needs a plant that linearises (a SimulatedPlant); tests/laws",
    "SimulatedPlant": "needs a CasADi model and a PID; tests/plants",
    "Trajectory": "a result record the toolkit builds",
    "TrialData": "a record a plant returns, checked by Plant.trial where it is read",
    "TrialRecord": "a result record the toolkit builds (History[k])",
    "UpdateResult": "a record a law returns, checked by Law.update where it is read",
}


#: Bad calls still accepted (none left): xfail while accepted, a failure once refused (then
#: remove them here).
KNOWN: dict[tuple[str, str, str], str] = {}


def _update(law: Any) -> Any:
    return law.update(np.zeros((1, N)), REF)


#: Bad values a constructor keeps and its first use refuses (the range of a gain depends on N).
AT_USE: dict[tuple[str, str, str], Callable[[Any], Any]] = {
    ("GradientILC", "beta", "negative"): _update,
    ("ProjectedGradientILC", "beta", "negative"): _update,
}


def kind(value: Any) -> str:
    """The kind of a valid argument, which picks its bad values."""
    if isinstance(value, bool):
        return "flag"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "number"
    if isinstance(value, str):
        return "text"
    if isinstance(value, Path):
        return "path"
    if isinstance(value, np.ndarray) or (
        isinstance(value, list) and value and not isinstance(value[0], str)
    ):
        return "array"
    if isinstance(value, list):
        return "names"
    if isinstance(value, ilc.LinearModel):
        return "model"
    if callable(value) and not hasattr(value, "update") and not hasattr(value, "run"):
        return "callable"
    return "object"


def bad_values(value: Any) -> dict[str, Any]:
    """The bad values of ``value``'s kind, by label."""
    common = {"object": object()}
    by_kind: dict[str, dict[str, Any]] = {
        "number": {
            "text": "1.0",
            "nan": np.nan,
            "inf": np.inf,
            "-inf": -np.inf,
            "negative": -1.0,
            "flag": True,
            "complex": 1j,
            "list": [1.0, 2.0],
        },
        "integer": {"fraction": 1.5, "text": "3", "negative": -1, "flag": True, "nan": np.nan},
        "text": {"number": 5, "unknown": "no-such-choice", "none": None},
        "flag": {"text": "yes", "number": 2, "none": None},
        "path": {"number": 5, "none": None},
        "names": {"text": "y", "numbers": [5], "empty": [], "none": None},
        "model": {"none": None, "text": "model", "number": 3.0},
        "callable": {"number": 5, "text": "f"},
        "object": {"none": None, "text": "x", "number": 5},
    }
    if kind(value) == "array":
        arr = np.asarray(value, dtype=float)
        bigger = np.zeros(tuple(s + 1 for s in arr.shape) or (2,))
        return {
            **common,
            "text": "1 2",
            "complex": arr + 1j,
            "ragged": [[1.0, 2.0], [3.0]],
            "nan": np.full(arr.shape, np.nan),
            "inf": np.full(arr.shape, np.inf),
            "shape": bigger,
            "empty": np.zeros((0,)),
            "none": None,
        }
    return {**common, **by_kind[kind(value)]}


#: Generated bad values that are valid input, with why (the call must succeed).
HANDLED: dict[tuple[str, str, str], str] = {
    **{
        ("Bounds", key, label): "a lower bound may be negative or -inf; an upper one +inf"
        for key, label in [
            ("u_min", "negative"),
            ("y_min", "negative"),
            ("u_min", "-inf"),
            ("y_min", "-inf"),
            ("u_max", "inf"),
            ("y_max", "inf"),
            ("du_max", "inf"),
            ("u_max", "list"),
            ("du_max", "list"),
            ("y_min", "list"),
            ("y_max", "list"),
            ("u_min", "none"),
            ("u_max", "none"),
            ("du_max", "none"),
            ("y_min", "none"),
            ("y_max", "none"),
        ]
    },
    ("Bounds", "u_max", "negative"): "u_min = -1 <= u_max = -1 holds",
    ("Bounds", "y_max", "negative"): "y_min = -2 <= y_max = -1 holds",
    ("SignalConstraint", "lower", "negative"): "-1 <= 1",
    ("SignalConstraint", "lower", "-inf"): "a free lower side",
    ("SignalConstraint", "upper", "inf"): "a free upper side",
    ("SignalConstraint", "rate", "inf"): "no rate limit",
    ("SignalConstraint", "upper", "negative"): "lower = -1 <= upper = -1 holds",
    ("SignalConstraint", "rate_of", "none"): "a linear rate limit",
    ("to_lifted", "signal", "nan"): "a reshape: NaN stays where it was",
    ("to_lifted", "signal", "inf"): "a reshape: inf stays where it was",
    ("to_lifted", "signal", "shape"): "any (channels, N) signal",
    ("from_lifted", "vector", "nan"): "a reshape: NaN stays where it was",
    ("from_lifted", "vector", "inf"): "a reshape: inf stays where it was",
    ("from_lifted", "vector", "empty"): "no samples: (channels, 0)",
    ("SignalConstraint", "label", "unknown"): "any label names the constraint",
    ("SignalConstraint", "signal", "unknown"): "any signal name (the plant logs it or not)",
    ("History", "law", "unknown"): "any law name",
    **{
        ("History", key, label): "a record keeps what it is given (the runner refuses a "
        "non-finite trial before it is recorded)"
        for key in ("inputs", "outputs", "errors", "reference")
        for label in ("nan", "inf")
    },
    ("LinearModel", "D", "none"): "no feed-through",
    ("LinearModel", "dt", "none"): "a continuous model",
    ("PID", "tf", "none"): "no derivative filter",
    ("PID", "channels", "none"): "one loop per gain",
    ("PTypeILC", "gain", "negative"): "a negative gain (a plant with negative CB)",
    ("PDTypeILC", "kp", "negative"): "a negative gain (a plant with negative CB)",
    ("PDTypeILC", "kd", "negative"): "a negative gain",
    ("FilterILC", "L", "negative"): "a negative learning gain",
    ("FilterILC", "Q", "none"): "no robustness filter",
    ("GradientILC", "beta", "none"): "the default gain 1/σ̄²",
    ("ProjectedGradientILC", "beta", "none"): "the default gain 1/σ̄²",
    ("ProjectedGradientILC", "bounds", "none"): "no bounds",
    ("ModelFreeGradientILC", "beta", "none"): "the default gain",
    ("LinearPlant", "offset", "none"): "no offset",
    ("LinearPlant", "x0", "none"): "a zero initial state",
    ("run_trials", "u0", "none"): "zeros",
    ("run_trials", "guard", "none"): "no guard",
    ("run_trials", "callback", "none"): "no callback",
    ("read_signals", "samples", "none"): "any number of samples",
    ("read_signals", "max_bytes", "none"): "the default limit",
    ("read_signals", "dt", "none"): "no time column check",
    ("write_signals", "dt", "none"): "no time column",
    ("PerturbedPlant", "x0_std", "none"): "no initial-state spread",
    ("model_inverse", "gain", "negative"): "a negative gain",
    ("History", "dt", "none"): "sample indices as time",
    ("LinearModel", "state_names", "none"): "default names",
    ("LinearModel", "input_names", "none"): "default names",
    ("LinearModel", "output_names", "none"): "default names",
    ("LinearModel", "relative_degree", "none"): "detected from the Markov parameters",
}


def _valid_call(name: str, tmp: Path) -> dict[str, Any]:
    return VALID[name](tmp)


def _assert_typed(call: Callable[[], Any], what: str, handled: str | None) -> None:
    """``call`` raises an ILCError saying what it expected, or (``handled``) succeeds."""
    if handled is not None:
        call()
        return
    try:
        call()
    except ilc.ILCError as exc:
        assert "expected" in str(exc), f"{what}: the message says nothing expected: {exc}"
        return
    except Exception as exc:
        pytest.fail(f"{what}: untyped {type(exc).__name__}: {exc}")
    pytest.fail(f"{what}: silently accepted")


def test_every_public_name_is_in_the_battery_or_says_why_not():
    names = {
        n
        for n in ilc.__all__
        if not (
            isinstance(getattr(ilc, n), type) and issubclass(getattr(ilc, n), Exception | Warning)
        )
    }
    assert names == set(VALID) | set(NOT_GENERATED), names ^ (set(VALID) | set(NOT_GENERATED))


def test_every_valid_call_is_valid(tmp_path):
    for name in VALID:
        getattr(ilc, name)(**_valid_call(name, tmp_path))


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("battery")


def _cases() -> list[tuple[str, str, str]]:
    """Every (name, parameter, label) of the battery, from the signatures and the valid calls."""
    out = []
    for name in VALID:
        sample = READ_SAMPLE if name == "read_signals" else VALID[name](Path("/unused"))
        for param in inspect.signature(getattr(ilc, name)).parameters:
            if param in sample:
                out += [(name, param, label) for label in bad_values(sample[param])]
    return out


GENERATED = _cases()


@pytest.mark.parametrize(
    ("name", "param", "label"), GENERATED, ids=["-".join(c) for c in GENERATED]
)
def test_a_generated_bad_call_is_refused_with_a_typed_error(folder, name, param, label):
    given = _valid_call(name, folder)
    given[param] = bad_values(given[param])[label]
    handled = HANDLED.get((name, param, label))
    what = f"{name}({param}={label})"
    if (name, param, label) in AT_USE:
        built = getattr(ilc, name)(**given)
        _assert_typed(lambda: AT_USE[name, param, label](built), f"{what}.update", None)
        return
    if (name, param, label) not in KNOWN:
        _assert_typed(lambda: getattr(ilc, name)(**given), what, handled)
        return
    try:
        _assert_typed(lambda: getattr(ilc, name)(**given), what, handled)
    except pytest.fail.Exception:
        pytest.xfail(KNOWN[name, param, label])
    pytest.fail(f"{what} is refused now: remove it from KNOWN")


def test_the_battery_holds_at_least_200_generated_calls():
    assert len(GENERATED) + len(EXTRA) >= 200


# -- the cases measured on the library, and method calls ------------------------------------------
UNSTABLE = ilc.LinearModel([[3.0]], [[1.0]], [[1.0]], dt=0.1)


def _history_file(tmp: Path, **meta: Any) -> Path:
    path = ilc.History(**_history(), dt=0.1, law="x").save(tmp / "h.npz")
    with np.load(path) as data:
        content = {k: data[k] for k in data.files}
    stored = json.loads(str(content["__metadata__"]))
    content["__metadata__"] = np.array(json.dumps({**stored, **meta}))
    np.savez(path, **content)
    return path


EXTRA: dict[str, Callable[[Path], Any]] = {
    "History.load(dt='x')": lambda tmp: ilc.History.load(_history_file(tmp, dt="x")),
    "History.load(dt=-1)": lambda tmp: ilc.History.load(_history_file(tmp, dt=-1)),
    "History.load(law=5)": lambda tmp: ilc.History.load(_history_file(tmp, law=5)),
    "History.load(empty file)": lambda tmp: ilc.History.load(_empty(tmp)),
    "GradientILC(pole at 3).update(N=700)": lambda tmp: ilc.GradientILC(UNSTABLE).update(
        np.zeros((1, 700)), np.ones((1, 700))
    ),
    "markov_parameters(10**12)": lambda tmp: MODEL.markov_parameters(10**12),
    "markov_parameters(0)": lambda tmp: MODEL.markov_parameters(0),
    "NormOptimalILC(Q=1e308).update": lambda tmp: ilc.NormOptimalILC(
        MODEL, 1e308, 1.0, method="lifted"
    ).update(np.zeros((1, N)), REF),
    "run_trials(guard='x')": lambda tmp: ilc.run_trials(
        ilc.LinearPlant(MODEL), ilc.GradientILC(MODEL), REF, 2, guard="x"
    ),
    "make_law(bounds={'u_maxx': 1})": lambda tmp: ilc.make_law(
        "projected_gradient", MODEL, bounds={"u_maxx": 1.0}
    ),
    "Bounds(u_max=-inf)": lambda tmp: ilc.Bounds(u_max=-np.inf),
    "Bounds(u_min=inf)": lambda tmp: ilc.Bounds(u_min=np.inf),
    "Bounds(y_min=[1, 2], y_max=[1, 2, 3])": lambda tmp: ilc.Bounds(y_min=[1, 2], y_max=[1, 2, 3]),
    "SignalConstraint(model=None)": lambda tmp: ilc.SignalConstraint("s", None),
    "SignalConstraint(rate_of=5)": lambda tmp: ilc.SignalConstraint("s", MODEL, rate_of=5),
    "GradientILC.update(e=NaN)": lambda tmp: ilc.GradientILC(MODEL).update(
        np.zeros((1, N)), np.full((1, N), np.nan)
    ),
    "GradientILC.update(e wrong shape)": lambda tmp: ilc.GradientILC(MODEL).update(
        np.zeros((1, N)), np.zeros((2, N))
    ),
    "NormOptimalILC.update(u of another N)": lambda tmp: ilc.NormOptimalILC(MODEL, 1.0, 0.1).update(
        np.zeros((1, N + 1)), REF
    ),
    "LinearModel.discretize(dt=-1)": lambda tmp: CONTINUOUS.discretize(-1.0),
    "LinearModel.discretize(dt='x')": lambda tmp: CONTINUOUS.discretize("x"),
    "LiftedOperator.matvec(wrong size)": lambda tmp: ilc.LiftedOperator(MODEL, N).matvec(
        np.zeros(N + 1)
    ),
    "History.probes(trial=0)": lambda tmp: ilc.History(**_history()).probes(0),
    "History.sample_times(channel=5)": lambda tmp: ilc.History(**_history()).sample_times(5),
    "closed_loop(pid='x')": lambda tmp: ilc.closed_loop(MODEL, "x"),
    "closed_loop(ilc_input='x')": lambda tmp: ilc.closed_loop(
        MODEL, ilc.PID(1.0, 0.0, 0.0, 0.1), ilc_input="x"
    ),
}


def _empty(tmp: Path) -> Path:
    path = tmp / "empty.npz"
    path.write_bytes(b"")
    return path


@pytest.mark.parametrize("what", sorted(EXTRA))
def test_a_named_bad_call_is_refused_with_a_typed_error(tmp_path, what):
    _assert_typed(lambda: EXTRA[what](tmp_path), what, None)
