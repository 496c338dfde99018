"""What ``ilc-opt init`` checks and records, and the checks every ``step`` repeats.

At init the configuration's model is built, the reference and ``u0`` are read
against its channel names and time grid, and the law is built and given one
test update on the model (a gain out of range, a broken custom cost or bounds
the first input violates show here, not after the first trial on the rig).

Two records keep a running experiment on the code it started with:

- **The model.** Its response to a seeded random input is stored as
  ``model_check.csv``; each step rebuilds the model from its factory and
  refuses it when that response changed.
- **The user's modules.** The experiment keeps referring to the user's source
  folder (the TOML file's): each step imports the factory and a custom law's
  callbacks from there again. Every module imported from that folder is
  recorded at init with the SHA-256 of its file (``state.json``'s ``code``);
  a step refuses to run when one of them changed (an edited ``costs.py``
  would silently change the law mid-experiment), unless told to accept the
  change (``--accept-changed-code``), which that trial's record keeps. The
  modules of that folder are compiled from their source files, never read
  from ``__pycache__`` (``ilc_opt._imports.search_path``), so the code
  that runs is the code whose digest was checked.

The limits a log is checked against are resolved here too: per output, the
``[limits]`` value, else :data:`DEFAULT_LIMIT_FACTOR` times the reference's
largest magnitude (that factor alone for a zero reference).

Output files (the reference, the logs, ``model_check.csv``) hold every output
on one clock, ``y(min r_i) ... y(N-1+max r_i)``: ``N`` rows when the outputs
share their relative degree, a few more when they do not; each output is
tracked on its own window of them (:func:`~ilc_opt.lifted.ltv.output_clock`).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from ilc_opt._imports import installed_roots, one_line, user_file
from ilc_opt._version import __version__
from ilc_opt.errors import ILCError, ModelError, ParameterError
from ilc_opt.experiment.config import MAX_CONFIG_BYTES, ExperimentConfig
from ilc_opt.experiment.store import dump_json, input_file, now, sha256
from ilc_opt.io.atomic import read_bounded
from ilc_opt.io.csv import format_signals, max_csv_bytes, read_signals
from ilc_opt.laws.wrapper import as_law
from ilc_opt.lifted.ltv import channel_windows, clock_response
from ilc_opt.systems.linear import LinearModel

__all__ = [
    "CONFIG",
    "CONFIG_FORMAT",
    "DEFAULT_LIMIT_FACTOR",
    "MAX_SAMPLES",
    "changed_modules",
    "check_model",
    "initial_files",
    "probe",
    "user_modules",
]

CONFIG, CONFIG_FORMAT = "config.json", "ilc-opt-experiment-config"
#: A log value beyond this times the reference's largest magnitude is refused by default.
DEFAULT_LIMIT_FACTOR = 1e6
#: The most samples a trial may have (a larger reference file is refused unread).
MAX_SAMPLES = 1_000_000
_PROBE_SEED = 20240611


def user_modules(folder: Path) -> dict[str, dict[str, str]]:
    """The imported modules whose file lies in ``folder`` (or below), with their digests.

    Modules of the Python installation (a virtual environment inside the
    folder included) are not the user's and are left out.

    Parameters
    ----------
    folder : pathlib.Path
        The user's source folder (the TOML file's).

    Returns
    -------
    dict
        Module name → ``{"file": absolute path, "sha256": digest of its bytes}``.
    """
    installed = installed_roots(folder)
    found = {}
    for name, module in sorted(sys.modules.items()):
        file = getattr(module, "__file__", None)
        if file and user_file(file, folder, installed) and Path(file).is_file():
            path = Path(file).resolve()
            found[name] = {"file": str(path), "sha256": sha256(path.read_bytes())}
    return found


def changed_modules(recorded: dict[str, dict[str, str]]) -> list[dict[str, Any]]:
    """The recorded modules whose file changed or is gone: name, file, digest now (None if gone).

    Parameters
    ----------
    recorded : dict
        ``state.json``'s ``code`` (from :func:`user_modules`).
    """
    changed = []
    for name, entry in recorded.items():
        try:
            digest: str | None = sha256(Path(entry["file"]).read_bytes())
        except OSError:
            digest = None
        if digest != entry["sha256"]:
            changed.append({"module": name, "file": entry["file"], "sha256": digest})
    return changed


def log_limits(cfg: ExperimentConfig, names: tuple[str, ...], reference: np.ndarray) -> list[float]:
    """Per output, the largest ``|y|`` a log may hold (see the module docstring)."""
    for key in cfg.limits:
        if key not in names:
            raise ParameterError(
                f"{cfg.source}: [limits] {key}: unknown output; expected some of {list(names)}"
            )
    scale = float(np.max(np.abs(reference))) or 1.0
    return [float(cfg.limits.get(n, DEFAULT_LIMIT_FACTOR * scale)) for n in names]


def probe(model: LinearModel, N: int) -> np.ndarray:
    """The model's response from rest to a seeded random input of ``N`` samples: its fingerprint.

    On the clock of the output files, ``(p, N + max r_i − min r_i)``; ``G u`` when
    the outputs share one relative degree.

    Parameters
    ----------
    model : LinearModel
        The experiment's discrete model.
    N : int
        Samples per trial of the experiment.
    """
    u = np.random.default_rng(_PROBE_SEED).standard_normal((model.n_inputs, N))
    return clock_response(model, u)


def initial_files(cfg: ExperimentConfig) -> tuple[dict[str, bytes], dict[str, Any]]:
    """Check everything ``init`` can check; the store's first files and the user's modules.

    Parameters
    ----------
    cfg : ExperimentConfig
        The configuration, from :func:`~ilc_opt.experiment.config.read_config`.

    Returns
    -------
    files : dict of str to bytes
        ``experiment.toml``, ``config.json``, ``reference.csv``,
        ``model_check.csv`` and ``inputs/trial_0001.csv``.
    code : dict
        The modules imported from the user's folder (:func:`user_modules`).
    """
    model = cfg.build_model()
    r, names_in, names_out = model.relative_degree, model.input_names, model.output_names
    size = max_csv_bytes(MAX_SAMPLES, len(names_out) + 1)
    first = min(model.relative_degrees)
    on_clock = read_signals(cfg.reference, names_out, dt=cfg.dt, first_index=first, max_bytes=size)
    reference = channel_windows(on_clock, model.relative_degrees)
    N = reference.shape[1]
    limits = log_limits(cfg, tuple(names_out), reference)
    u0 = np.zeros((model.n_inputs, N))
    if cfg.u0 is not None:
        u0 = read_signals(cfg.u0, names_in, N, dt=cfg.dt, first_index=0)
    law = as_law(cfg.build_law(model))
    try:  # a test update on the model: bad gains, broken costs, bounds u0 violates
        law.check_initial(u0)
        law.update(u0, np.zeros_like(reference), y=reference, signals={})
    except ILCError as exc:
        exc.args = (f"{cfg.source}: [law] a test update on the model failed: {one_line(exc)}",)
        raise
    except (Exception, SystemExit) as exc:  # the user's code (a custom cost): one line
        raise ParameterError(
            f"{cfg.source}: [law] a test update on the model failed: {type(exc).__name__}: "
            f"{one_line(exc)}"
        ) from exc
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
        "log_limits": limits,
    }
    files = {
        "experiment.toml": read_bounded(cfg.source, MAX_CONFIG_BYTES, "a TOML configuration"),
        CONFIG: dump_json(meta),
        "reference.csv": format_signals(on_clock, names_out, dt=cfg.dt, first_index=first),
        "model_check.csv": format_signals(probe(model, N), names_out, dt=cfg.dt, first_index=first),
        input_file(1): format_signals(u0, names_in, dt=cfg.dt),
    }
    return files, user_modules(cfg.folder)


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
