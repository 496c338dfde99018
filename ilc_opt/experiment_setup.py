"""What ``ilc-opt init`` checks and writes, and the model check every ``step`` repeats.

At init the configuration's model is built, the reference and ``u0`` are read
against its channel names and time grid, and the law is built and given one
test update on the model (a gain out of range, a broken custom cost or bounds
the first input violates show here, not after the first bench trial). The
model's response to a seeded random input is stored as ``model_check.csv``;
each step rebuilds the model from its factory and refuses it when that
response changed, so an edited factory cannot silently change the model of a
running experiment.

Output files (the reference, the logs, ``model_check.csv``) hold every output
on one clock, ``y(min r_i) ... y(N-1+max r_i)``: ``N`` rows when the outputs
share their relative degree, a few more when they do not; each output is
tracked on its own window of them (:func:`~ilc_opt._ltv.output_clock`).
"""

from __future__ import annotations

import numpy as np

from . import __version__
from ._imports import one_line
from ._ltv import channel_windows, clock_response
from .config import ExperimentConfig
from .csvio import format_signals, read_signals
from .errors import ILCError, ModelError
from .linear import LinearModel
from .store import dump_json, input_file, now

__all__ = ["CONFIG", "CONFIG_FORMAT", "check_model", "initial_files", "probe"]

CONFIG, CONFIG_FORMAT = "config.json", "ilc-opt-experiment-config"
_PROBE_SEED = 20240611


def probe(model: LinearModel, N: int) -> np.ndarray:
    """The model's response from rest to a seeded random input of ``N`` samples: its fingerprint.

    On the clock of the output files, ``(p, N + max r_i − min r_i)``; ``G u`` when
    the outputs share one relative degree.

    Parameters
    ----------
    model : LinearModel
        A discrete model.
    N : int
        Samples per trial.
    """
    u = np.random.default_rng(_PROBE_SEED).standard_normal((model.n_inputs, N))
    return clock_response(model, u)


def initial_files(cfg: ExperimentConfig) -> dict[str, bytes]:
    """Check everything ``init`` can check; the store's first files (name → bytes).

    Parameters
    ----------
    cfg : ExperimentConfig
        The configuration, from :func:`~ilc_opt.config.read_config`.

    Returns
    -------
    dict of str to bytes
        ``experiment.toml``, ``config.json``, ``reference.csv``,
        ``model_check.csv`` and ``inputs/trial_0001.csv``.
    """
    model = cfg.build_model()
    r, names_in, names_out = model.relative_degree, model.input_names, model.output_names
    first = min(model.relative_degrees)
    on_clock = read_signals(cfg.reference, names_out, dt=cfg.dt, first_index=first)
    reference = channel_windows(on_clock, model.relative_degrees)
    N = reference.shape[1]
    u0 = np.zeros((model.n_inputs, N))
    if cfg.u0 is not None:
        u0 = read_signals(cfg.u0, names_in, N, dt=cfg.dt, first_index=0)
    law = cfg.build_law(model)
    try:  # a test update on the model: bad gains, broken costs, bounds u0 violates
        if hasattr(law, "check_initial"):
            law.check_initial(u0)
        law.update(u0, np.zeros_like(reference), y=reference, signals={})
    except ILCError as exc:
        exc.args = (f"{cfg.source}: [law] a test update on the model failed: {one_line(exc)}",)
        raise
    meta = {
        "format": CONFIG_FORMAT,
        "version": 1,
        "created": now(),
        "ilc_opt_version": __version__,
        "config": cfg.to_json(),
        "samples": N,
        "relative_degree": r if isinstance(r, int) else list(r),
        "input_names": list(names_in),
        "output_names": list(names_out),
    }
    return {
        "experiment.toml": cfg.source.read_bytes(),
        CONFIG: dump_json(meta),
        "reference.csv": format_signals(on_clock, names_out, dt=cfg.dt, first_index=first),
        "model_check.csv": format_signals(probe(model, N), names_out, dt=cfg.dt, first_index=first),
        input_file(1): format_signals(u0, names_in, dt=cfg.dt),
    }


def check_model(
    model: LinearModel,
    cfg: ExperimentConfig,
    names: tuple[tuple[str, ...], tuple[str, ...], int],
    stored: np.ndarray,
) -> LinearModel:
    """Refuse a rebuilt model that is not the model of init.

    Parameters
    ----------
    model : LinearModel
        The model the factory returns now.
    cfg : ExperimentConfig
        The experiment's configuration (for messages).
    names : tuple
        ``(input_names, output_names, relative_degree)`` recorded at init.
    stored : ndarray, shape (p, N)
        ``model_check.csv``: the response of the model of init to :func:`probe`.

    Returns
    -------
    LinearModel
        ``model``.

    Raises
    ------
    ModelError
        When its channels, relative degree or response differ.
    """
    got = (tuple(model.input_names), tuple(model.output_names), model.relative_degree)
    if got != names:
        raise ModelError(
            f"[model] factory: expected {cfg.factory!r} to return the model of init (inputs "
            f"{list(names[0])}, outputs {list(names[1])}, relative degree {names[2]}), got "
            f"{list(got[0])}, {list(got[1])}, {got[2]}"
        )
    spread = max(model.relative_degrees) - min(model.relative_degrees)
    now_ = probe(model, stored.shape[1] - spread)
    change = float(np.linalg.norm(now_ - stored) / max(float(np.linalg.norm(stored)), 1e-300))
    if change > 1e-8:
        raise ModelError(
            f"[model] factory: {cfg.factory!r} returns another model than at init (relative "
            f"change {change:.3g} of its response to a test input, expected below 1e-8); an "
            f"experiment's law trusts one model, start a new experiment"
        )
    return model
