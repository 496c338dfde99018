"""run_trials and History: the trial loop against dense lifted algebra, files, plots."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ilc_opt import (
    PID,
    DimensionError,
    FileFormatError,
    GradientILC,
    History,
    LinearModel,
    LinearPlant,
    NonFiniteError,
    ParameterError,
    PTypeILC,
    TrialData,
    UpdateResult,
    lifted_matrix,
    run_trials,
    to_lifted,
)

N, TRIALS = 20, 6


@pytest.fixture
def run(square_model, rng):
    """A gradient-ILC run on a LinearPlant with offset and initial state, plus its inputs."""
    x0 = rng.standard_normal(4)
    offset = rng.standard_normal((2, N))
    identity = LinearModel(np.zeros((1, 1)), np.zeros((1, 2)), np.zeros((2, 1)), np.eye(2), 0.1)
    plant = LinearPlant(square_model, offset=offset, x0=x0, signal_models={"u_self": identity})
    reference = rng.standard_normal((2, N))
    law = GradientILC(square_model)
    hist = run_trials(plant, law, reference, TRIALS)
    return hist, plant, law, reference


def test_history_shapes_and_first_trial(run):
    hist, plant, _, reference = run
    assert hist.trials == TRIALS
    assert hist.inputs.shape == (TRIALS, 2, N)
    assert hist.outputs.shape == hist.errors.shape == (TRIALS, 2, N)
    np.testing.assert_array_equal(hist.inputs[0], np.zeros((2, N)))
    np.testing.assert_allclose(hist.outputs[0], plant.run(np.zeros((2, N))).y, rtol=1e-14)
    np.testing.assert_array_equal(hist.reference, reference)
    np.testing.assert_allclose(hist.errors, reference[None] - hist.outputs, rtol=1e-15)
    assert hist.law == "gradient"
    assert hist.dt == plant.dt
    assert hist.signals["u_self"].shape == (TRIALS, 2, N)
    np.testing.assert_allclose(hist.signals["u_self"], hist.inputs, rtol=1e-15, atol=1e-15)


def test_error_norms(run):
    hist = run[0]
    for k in range(TRIALS):
        assert hist.error_norms[k] == pytest.approx(np.sqrt(np.sum(hist.errors[k] ** 2)))
    assert hist.channel_error_norms.shape == (TRIALS, 2)
    np.testing.assert_allclose(hist.channel_error_norms, np.sqrt(np.sum(hist.errors**2, axis=2)))
    np.testing.assert_allclose(np.linalg.norm(hist.channel_error_norms, axis=1), hist.error_norms)


def test_trajectory_is_the_dense_gradient_recursion(run, shifted):
    hist, plant, _, reference = run
    model = plant.model
    G = lifted_matrix(model, N)
    beta = hist.betas[0]  # 1/σ̄² with the certified σ̄: the exact one within 1e-9
    assert beta == pytest.approx(1 / np.linalg.norm(G, 2) ** 2, rel=1e-8)
    # e_1 = r − (free response + offset); then e_{k+1} = (I − β G Gᵀ) e_k.
    free = shifted(model, 1, np.zeros((2, N)), plant.x0) + plant.offset
    e = to_lifted(reference - free)
    u = np.zeros(2 * N)
    M = np.eye(2 * N) - beta * G @ G.T
    for k in range(TRIALS):
        np.testing.assert_allclose(to_lifted(hist.errors[k]), e, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(to_lifted(hist.inputs[k]), u, rtol=1e-9, atol=1e-12)
        u = u + beta * G.T @ e
        e = M @ e
    np.testing.assert_allclose(hist.betas[:-1], beta, rtol=1e-12)
    assert np.isnan(hist.betas[-1]) and np.isnan(hist.predicted_error_norms[-1])
    np.testing.assert_allclose(hist.predicted_error_norms[:-1], hist.error_norms[1:], rtol=1e-9)
    assert np.all(hist.update_times[:-1] >= 0) and np.isnan(hist.update_times[-1])


def test_u0_is_the_first_input(square_model, rng):
    u0 = rng.standard_normal((2, N))
    plant = LinearPlant(square_model)
    hist = run_trials(plant, PTypeILC(0.1), np.zeros((2, N)), 3, u0=u0)
    np.testing.assert_array_equal(hist.inputs[0], u0)
    np.testing.assert_allclose(hist.inputs[1], u0 + 0.1 * hist.errors[0], rtol=1e-14)
    assert np.all(np.isnan(hist.betas))  # P-type reports no gain
    assert hist.law == "p_type"


def test_history_of_a_relative_degree_two_plant(make_model, tmp_path):
    model = make_model(4, 2, 2, relative_degree=2, dt=0.05)
    hist = run_trials(LinearPlant(model), GradientILC(model), np.ones((2, N)), 2)
    assert hist.relative_degree == 2
    # Outputs are y(2) ... y(N+1): their times start two samples in.
    np.testing.assert_allclose(hist.time, 0.05 * np.arange(2, N + 2))
    assert History.load(hist.save(tmp_path / "r2.npz")).relative_degree == 2


def test_single_trial_runs_no_update(square_model):
    class NoUpdate:
        name = "never"

        def update(self, *args, **kwargs):
            pytest.fail("a law was asked to update after the last trial")

    hist = run_trials(LinearPlant(square_model), NoUpdate(), np.ones((2, N)), 1)
    assert hist.trials == 1


# -- files -------------------------------------------------------------------------------
def assert_same_history(a: History, b: History) -> None:
    for name in (
        "inputs",
        "outputs",
        "errors",
        "reference",
        "betas",
        "predicted_error_norms",
        "update_times",
    ):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert set(a.signals) == set(b.signals)
    for key in a.signals:
        np.testing.assert_array_equal(a.signals[key], b.signals[key])
    assert (a.dt, a.input_names, a.output_names, a.law) == (
        b.dt,
        b.input_names,
        b.output_names,
        b.law,
    )
    assert a.metadata == b.metadata
    assert a.relative_degree == b.relative_degree


def test_save_load_round_trip(run, tmp_path):
    hist = run[0]
    hist.metadata = {"note": "bench 3", "gains": [1.0, 2.5], "nested": {"ok": True}}
    hist.signals["rotor_speeds"] = np.arange(TRIALS * 4 * N, dtype=float).reshape(TRIALS, 4, N)
    path = hist.save(tmp_path / "sub" / "run.npz")
    assert path.exists()
    assert [p.name for p in path.parent.iterdir()] == ["run.npz"]  # no temporary left
    back = History.load(path)
    assert_same_history(hist, back)
    assert back.input_names == run[1].input_names == ("u0", "u1")
    assert back.trials == TRIALS


def test_an_interrupted_save_keeps_the_old_file_and_a_failed_flush_is_reported(
    run, tmp_path, monkeypatch
):
    """History.save is the one atomic writer's: a save that fails while writing leaves the
    previous file whole and no temporary behind; a folder that cannot be flushed to disk is
    an error, not silence."""
    import ilc_opt.io.atomic as atomic

    path = run[0].save(tmp_path / "run.npz")
    before = path.read_bytes()
    with monkeypatch.context() as patch:
        patch.setattr(np, "savez", lambda fh, **arrays: fh.write(b"half") and 1 / 0)
        with pytest.raises(ZeroDivisionError):
            run[0].save(path)
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["run.npz"]

    def no_flush(folder, **where):
        raise OSError("fsync of the folder failed")

    monkeypatch.setattr(atomic, "fsync_dir", no_flush)
    with pytest.raises(OSError, match="fsync of the folder failed"):
        run[0].save(tmp_path / "other.npz")


def test_save_load_without_sample_time(tmp_path):
    hist = History(
        inputs=np.ones((2, 1, 3)),
        outputs=np.zeros((2, 1, 3)),
        errors=np.ones((2, 1, 3)),
        reference=np.ones((1, 3)),
    )
    assert hist.output_names == ("y0",) and hist.input_names == ("u0",)
    assert np.all(np.isnan(hist.betas))
    back = History.load(hist.save(tmp_path / "h.npz"))
    assert_same_history(hist, back)
    assert back.dt is None
    np.testing.assert_array_equal(hist.time, [1.0, 2.0, 3.0])


def test_load_rejects_other_files(tmp_path):
    text = tmp_path / "notes.npz"
    text.write_text("not an archive")
    with pytest.raises(FileFormatError):
        History.load(text)
    plain = tmp_path / "plain.npz"
    np.savez(plain, inputs=np.zeros(3))
    with pytest.raises(FileFormatError, match="metadata"):
        History.load(plain)
    other = tmp_path / "other.npz"
    np.savez(other, __metadata__=np.array(json.dumps({"format": "something", "version": 1})))
    with pytest.raises(FileFormatError, match="format"):
        History.load(other)
    newer = tmp_path / "newer.npz"
    np.savez(newer, __metadata__=np.array(json.dumps({"format": "ilc-opt-history", "version": 99})))
    with pytest.raises(FileFormatError, match="version"):
        History.load(newer)


def test_load_rejects_history_with_missing_arrays(run, tmp_path):
    path = run[0].save(tmp_path / "full.npz")
    with np.load(path) as data:
        kept = {k: data[k] for k in data.files if k != "outputs"}
    np.savez(tmp_path / "cut.npz", **kept)
    with pytest.raises(FileFormatError):
        History.load(tmp_path / "cut.npz")


def test_load_reads_the_gains_of_a_file_written_as_steps(run, tmp_path):
    """Files written before ``History.betas`` was named so hold the gains as ``steps``."""
    hist = run[0]
    path = hist.save(tmp_path / "new.npz")
    with np.load(path) as data:
        arrays = {("steps" if k == "betas" else k): data[k] for k in data.files}
    assert "steps" in arrays and "betas" not in arrays
    np.savez(tmp_path / "old.npz", **arrays)
    old = History.load(tmp_path / "old.npz")
    np.testing.assert_array_equal(old.betas, hist.betas)
    assert np.isfinite(old.betas[:-1]).all()
    np.testing.assert_array_equal(old.inputs, hist.inputs)


def _history_arrays() -> dict:
    names = ("inputs", "outputs", "errors", "reference")
    arrays = {k: np.zeros((1, 1, 2)) for k in names}
    arrays["reference"] = np.zeros((1, 2))
    arrays.update({k: np.zeros(1) for k in ("betas", "predicted_error_norms", "update_times")})
    return arrays


@pytest.mark.parametrize(
    "metadata",
    [
        "not json {",
        json.dumps([1, 2]),
        json.dumps({"format": "ilc-opt-history", "version": 1}),  # no dt, names, law, ...
    ],
    ids=["not-json", "not-a-dict", "missing-keys"],
)
def test_load_rejects_malformed_metadata(tmp_path, metadata):
    path = tmp_path / "bad.npz"
    np.savez(path, __metadata__=np.array(metadata), **_history_arrays())
    with pytest.raises(FileFormatError):
        History.load(path)


def test_load_of_a_missing_file_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        History.load(tmp_path / "absent.npz")


# -- failures ------------------------------------------------------------------------------
class CountingPlant:
    """A plant that returns ``y = u`` and NaN from trial ``nan_at`` on."""

    n_inputs = n_outputs = 2
    relative_degree = 0

    def __init__(self, nan_at: int):
        self.calls, self.nan_at = 0, nan_at

    def run(self, u):
        self.calls += 1
        y = np.array(u, dtype=float)
        if self.calls >= self.nan_at:
            y[1, 3] = np.nan
        return TrialData(y=y)


def test_nan_output_stops_the_run():
    plant = CountingPlant(nan_at=3)
    updates = []

    class Law:
        name = "recording"

        def update(self, u, e, y=None, signals=None):
            updates.append(e)
            return UpdateResult(u=u + 0.5 * e)

    with pytest.raises(NonFiniteError, match="trial 3") as info:
        run_trials(plant, Law(), np.ones((2, N)), 10)
    assert isinstance(info.value, ValueError)
    assert plant.calls == 3
    assert len(updates) == 2  # never learned from the NaN trial


def test_nan_from_the_law_stops_the_run():
    class BadLaw:
        name = "bad"

        def update(self, u, e, y=None, signals=None):
            return UpdateResult(u=np.full_like(u, np.inf))

    plant = CountingPlant(nan_at=100)
    with pytest.raises(NonFiniteError):
        run_trials(plant, BadLaw(), np.ones((2, N)), 5)
    assert plant.calls == 1


def test_run_trials_validation(square_model):
    plant = LinearPlant(square_model)
    law = GradientILC(square_model)
    with pytest.raises(DimensionError, match="reference"):
        run_trials(plant, law, np.zeros((3, N)), 3)
    with pytest.raises(DimensionError, match="u0"):
        run_trials(plant, law, np.zeros((2, N)), 3, u0=np.zeros((2, N + 1)))
    for trials in (0, -1, 2.5, True):
        with pytest.raises(ParameterError, match="trials"):
            run_trials(plant, law, np.zeros((2, N)), trials)

    class ShortPlant(CountingPlant):
        relative_degree = 1  # the samples of the law's model

        def run(self, u):
            return TrialData(y=np.zeros((2, N - 1)))

    with pytest.raises(DimensionError, match="trial 1"):
        run_trials(ShortPlant(100), law, np.zeros((2, N)), 2)


def test_non_positive_sample_times_raise():
    for dt in (0.0, -0.02):
        with pytest.raises(ParameterError, match="dt"):
            LinearModel([[1.0]], [[1.0]], [[1.0]], dt=dt)
        with pytest.raises(ParameterError, match="dt"):
            PID(1.0, 0.0, 0.0, dt)


# -- plots ----------------------------------------------------------------------------------
def test_plot_convergence(run):
    import matplotlib.pyplot as plt
    from matplotlib.axes import Axes

    hist = run[0]
    ax = hist.plot_convergence(baseline=1.0)
    assert isinstance(ax, Axes)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), hist.error_norms)
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), np.arange(1, TRIALS + 1))
    assert ax.get_yscale() == "log"
    ax = hist.plot_convergence(channels=True, baseline=[1.0, 2.0])
    np.testing.assert_allclose(ax.lines[0].get_ydata(), hist.channel_error_norms[:, 0])
    plt.close("all")


def test_plot_tracking(run):
    import matplotlib.pyplot as plt
    from matplotlib.axes import Axes

    hist = run[0]
    axes = hist.plot_tracking()
    assert len(axes) == 2 and all(isinstance(a, Axes) for a in axes)
    # Reference first, then trials 1, (T+1)//2 and T.
    np.testing.assert_array_equal(axes[1].lines[0].get_ydata(), hist.reference[1])
    np.testing.assert_array_equal(axes[1].lines[-1].get_ydata(), hist.outputs[-1, 1])
    np.testing.assert_allclose(axes[0].lines[0].get_xdata(), hist.dt * np.arange(1, N + 1))
    axes = hist.plot_tracking([2], channels=[1])
    assert len(axes) == 1
    np.testing.assert_array_equal(axes[0].lines[1].get_ydata(), hist.outputs[1, 1])
    with pytest.raises(DimensionError, match="trials"):
        hist.plot_tracking([TRIALS + 1])
    plt.close("all")


def test_load_refuses_a_plain_npy_file(tmp_path):
    path = tmp_path / "array.npy"
    np.save(path, np.zeros(3))
    with pytest.raises(FileFormatError, match="array"):
        History.load(path)


def test_from_lifted_refuses_a_length_that_does_not_fit():
    from ilc_opt import DimensionError, from_lifted

    with pytest.raises(DimensionError, match="multiple of 2"):
        from_lifted(np.zeros(5), 2)
