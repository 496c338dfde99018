"""Systems in and out of python-control, for :class:`~ilc_opt.LinearModel` (no import of it).

python-control stays optional: :func:`statespace_parts` reads anything with
``A, B, C, D`` attributes without it (its ``StateSpace`` included) and needs
it only to turn a ``TransferFunction`` or another ``InputOutputSystem`` into
a state space (a MIMO transfer function without Slycot entry by entry,
:func:`entrywise_statespace`); :func:`to_statespace` needs it (a clear
:class:`~ilc_opt.ModelError` when it is missing).

Channel names follow python-control's labels, with its default indexed
labels of a single channel (``u[0]``, ``y[0]``) read as ``u``, ``y`` and of
several as ``u0, u1, ...``.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from ilc_opt.errors import ModelError

__all__ = [
    "entrywise_statespace",
    "is_control_system",
    "require_control",
    "statespace_parts",
    "to_statespace",
]

_INDEXED = re.compile(r"^([A-Za-z_]\w*)\[(\d+)\]$")


def require_control(what: str) -> Any:
    """``control``, or a :class:`~ilc_opt.ModelError` saying that ``what`` needs it."""
    try:
        import control
    except ImportError:
        raise ModelError(
            f"{what}: needs python-control, which is not installed (it is optional): "
            f"`pip install control`"
        ) from None
    return control


def is_control_system(obj: Any) -> bool:
    """Whether ``obj`` is a python-control ``InputOutputSystem`` (without importing control)."""
    return any(
        c.__name__ == "InputOutputSystem" and c.__module__.startswith("control")
        for c in type(obj).__mro__
    )


def _clean(labels: Any, size: int) -> list[str] | None:
    """python-control's labels, with its indexed defaults ``x[i]`` read as ``x`` or ``xi``."""
    if labels is None:
        return None
    labels = [str(name) for name in labels]
    out = []
    for name in labels:
        match = _INDEXED.match(name)
        if match is None:
            out.append(name)
        else:
            out.append(match[1] if size == 1 else f"{match[1]}{match[2]}")
    return out if len(set(out)) == len(out) else labels


def statespace_parts(obj: Any) -> tuple[tuple[np.ndarray, ...], float | None, dict[str, list]]:
    """``(A, B, C, D)``, ``dt`` and channel names of a state space, transfer function or system.

    Objects with ``A, B, C, D`` attributes (python-control's ``StateSpace``,
    or any of your own) are read directly; any other python-control
    ``InputOutputSystem`` (a ``TransferFunction``, an interconnection of
    linear systems) goes through ``control.ss`` first.

    Parameters
    ----------
    obj : object
        The system. Its ``dt``: ``None`` or ``0`` continuous, a positive
        number the sample time in s.

    Returns
    -------
    matrices : tuple of ndarray
        ``A, B, C, D``.
    dt : float or None
        ``None`` for a continuous system.
    names : dict
        ``state_names``, ``input_names``, ``output_names`` where it has labels.

    Raises
    ------
    ModelError
        When it cannot be turned into a state space (a nonlinear system, a
        non-system), or has ``dt=True`` (discrete with no sample time), or it
        needs python-control and that is not installed.
    """
    if not all(hasattr(obj, name) for name in "ABCD"):
        if not is_control_system(obj):
            raise ModelError(
                f"from_statespace: expected a python-control system or an object with A, B, "
                f"C, D attributes, got {type(obj).__name__}"
            )
        control = require_control("from_statespace")
        try:
            obj = control.ss(obj)
        except (TypeError, ValueError, NotImplementedError) as exc:
            if not (
                isinstance(exc, NotImplementedError) and isinstance(obj, control.TransferFunction)
            ):
                raise ModelError(
                    f"from_statespace: python-control cannot turn this {type(obj).__name__} into "
                    f"a state space ({exc}); linearise a nonlinear system first"
                ) from None
            obj = entrywise_statespace(control, obj)  # a MIMO transfer function, no Slycot
    dt = getattr(obj, "dt", None)
    if dt is True:
        raise ModelError(
            "from_statespace: the system is discrete with an unspecified sample "
            "time (dt=True); give it a numeric dt"
        )
    dt = None if dt is None or dt == 0 else float(dt)
    A, B, C, D = (np.asarray(getattr(obj, name), dtype=float) for name in "ABCD")
    names = {}
    for ours, theirs, size in (
        ("state_names", "state_labels", A.shape[0]),
        ("input_names", "input_labels", B.shape[1] if B.ndim == 2 else 1),
        ("output_names", "output_labels", C.shape[0] if C.ndim == 2 else 1),
    ):
        labels = _clean(getattr(obj, theirs, None), size)
        if labels is not None:
            names[ours] = labels
    return (A, B, C, D), dt, names


def entrywise_statespace(control: Any, tf: Any) -> Any:
    """A state space of a (MIMO) transfer function, realised entry by entry.

    python-control needs Slycot to realise a MIMO ``TransferFunction``; without
    it, each entry ``G_ij`` is realised on its own (``control.ss`` of a SISO
    transfer function needs only SciPy) and the realisations are put side by
    side: ``A = diag(A_ij)``, ``B`` feeds input ``j`` to the blocks of column
    ``j``, ``C`` sums the blocks of row ``i`` into output ``i``, ``D_ij`` the
    entries' feedthroughs. The map from inputs to outputs is ``G`` exactly
    (the same Markov parameters); the state has ``Σ deg G_ij`` entries, more
    than a minimal realisation when entries share poles.
    """
    p, m = tf.noutputs, tf.ninputs
    parts = [
        (i, j, control.ss(control.tf(tf.num[i][j], tf.den[i][j], tf.dt)))
        for i in range(p)
        for j in range(m)
    ]
    n = sum(part.nstates for _, _, part in parts)
    A, B, C, D = np.zeros((n, n)), np.zeros((n, m)), np.zeros((p, n)), np.zeros((p, m))
    k = 0
    for i, j, part in parts:
        q = part.nstates
        A[k : k + q, k : k + q] = part.A
        B[k : k + q, j] = np.asarray(part.B).reshape(q)
        C[i, k : k + q] = np.asarray(part.C).reshape(q)
        D[i, j] = np.asarray(part.D).reshape(())
        k += q
    return control.ss(
        A, B, C, D, tf.dt, inputs=list(tf.input_labels), outputs=list(tf.output_labels)
    )


def to_statespace(model: Any) -> Any:
    """``model`` as a python-control ``StateSpace`` with its names and ``dt`` (``0`` if continuous).

    Raises
    ------
    ModelError
        When python-control is not installed, or the model is time-varying.
    """
    control = require_control("to_statespace")
    if model.is_time_varying:
        raise ModelError(
            "to_statespace: expected a time-invariant model, got one that varies over "
            f"{model.horizon} samples (python-control's StateSpace is LTI)"
        )
    return control.ss(
        model.A,
        model.B,
        model.C,
        model.D,
        0 if model.dt is None else model.dt,
        states=list(model.state_names),
        inputs=list(model.input_names),
        outputs=list(model.output_names),
    )
