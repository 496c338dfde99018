"""python-control both ways, and ILC at the plant input of a python-control closed loop.

Systems go in through :meth:`LinearModel.from_statespace
<ilc_opt.LinearModel.from_statespace>` (a ``StateSpace``, a
``TransferFunction``, any system ``control.ss`` converts; laws and plants
convert one where a model is expected) and out through
:meth:`~ilc_opt.LinearModel.to_statespace`. :func:`closed_loop_ilc` builds what
ILC added at the plant input of a feedback loop needs. python-control stays
optional (a clear :class:`~ilc_opt.ModelError` where it is needed and missing).
ILC may also shift the loop's reference instead (``at="reference"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ilc_opt._checks import as_signal
from ilc_opt.errors import ArgumentError, ModelError
from ilc_opt.systems.feedback import ilc_signal_names
from ilc_opt.systems.linear import LinearModel, require_model

if TYPE_CHECKING:  # pragma: no cover
    from ilc_opt.plants.linear import LinearPlant

__all__ = ["ClosedLoopILC", "closed_loop_ilc"]


@dataclass(frozen=True)
class ClosedLoopILC:
    """ILC in a feedback loop (at the plant input or the reference): what a law and a plant need.

    Attributes
    ----------
    model : LinearModel
        From the ILC signal ``f`` (added to the controller's output at the
        plant input, or to the reference) to the plant outputs, through the
        loop; the law's model.
    offset : ndarray, shape (p, N)
        The loop's outputs for ``f = 0`` (its response to the reference) on
        the samples ``y(r) ... y(N-1+r)`` of the model's relative degree ``r``.
    signal_models : dict of str to (LinearModel, ndarray)
        ``"u"``: the total plant input ``controller output + f``;
        ``"u_controller"``: the controller's output (the same signal when
        ``f`` shifts the reference); each as a model from ``f`` and its
        response to the reference, on its own grid (as
        :class:`~ilc_opt.LinearPlant` logs them).
    """

    model: LinearModel
    offset: np.ndarray
    signal_models: dict[str, tuple[LinearModel, np.ndarray]]

    def __post_init__(self) -> None:
        # One built by hand may hold python-control systems: converted as a law's model is.
        object.__setattr__(self, "model", require_model(self.model, "ClosedLoopILC model"))

    def __repr__(self) -> str:
        """The model, its output names, and the shapes of the offset and signals: no arrays."""
        signals = ", ".join(
            f"{name} {np.shape(off)}" for name, (_, off) in self.signal_models.items()
        )
        return (
            f"ClosedLoopILC(model={self.model!r}, outputs={self.model.output_names}, "
            f"offset {np.shape(self.offset)}, signal models {signals or 'none'})"
        )

    def plant(self) -> LinearPlant:
        """The loop as a :class:`~ilc_opt.LinearPlant` logging ``u`` and ``u_controller``."""
        from ilc_opt.plants.linear import LinearPlant

        return LinearPlant(self.model, self.offset, signal_models=self.signal_models)


def closed_loop_ilc(
    plant: Any, controller: Any, reference: Any, *, at: str = "input"
) -> ClosedLoopILC:
    """The loop ``u = C(r − y) + f``, ``y = P u`` with the ILC signal ``f`` at the plant input.

    With ``at="reference"`` the ILC signal shifts the reference instead,
    ``u = C(r + f − y)``: ``f`` has one channel per output and the law's model
    is the loop from the reference to the outputs (the heuristic ILC of
    IterativeLearningControl2.jl, ``HeuristicILC(Q, L, :ref)``, learns there).

    With ``M = (I + D_c D_p)⁻¹`` the loop's algebraic equation gives
    ``u = M(−D_c C_p x_p + C_c x_c + D_c r + f)`` and then, on the state
    ``x = [x_p; x_c]``, ``x⁺ = A x + B_r r + B_f f`` with
    ``A = diag(A_p, A_c) + [B_p; 0] K_u − [0; B_c] C_y`` (``K_u`` the gain
    from ``x`` to ``u``, ``C_y = [C_p 0] + D_p K_u``).

    Parameters
    ----------
    plant, controller : LinearModel or control system
        Discrete, with the same ``dt``; ``plant`` has ``m`` inputs and ``p``
        outputs, ``controller`` ``p`` inputs (the error ``r − y``) and ``m``
        outputs (negative feedback).
    reference : array_like, shape (p, N)
        The loop's setpoint ``r(0) ... r(N-1)``, held at ``r(N-1)`` after (for
        the samples up to ``N-1+r``).
    at : {"input", "reference"}
        Where the ILC signal enters: added to the controller's output at the
        plant input, or to the reference.

    Returns
    -------
    ClosedLoopILC
        The law's model, the offset and the named signals; ``.plant()`` the
        simulated loop.

    Raises
    ------
    ModelError
        When a system is continuous, the sizes or sample times differ, or the
        loop is algebraically ill-posed (``I + D_c D_p`` singular).
    ArgumentError
        When ``at`` is neither ``"input"`` nor ``"reference"``.
    """
    if not isinstance(at, str) or at not in ("input", "reference"):
        raise ArgumentError(f"at: expected 'input' or 'reference', got {at!r}")
    P, K = require_model(plant, "closed_loop_ilc plant"), require_model(controller, "controller")
    m, p = P.n_inputs, P.n_outputs
    if (K.n_inputs, K.n_outputs) != (p, m) or not np.isclose(K.dt, P.dt, rtol=1e-9, atol=0):
        raise ModelError(
            f"closed_loop_ilc: expected a controller with {p} inputs, {m} outputs and dt={P.dt}, "
            f"got {K.n_inputs} inputs, {K.n_outputs} outputs and dt={K.dt}"
        )
    r = as_signal(reference, p, None, "reference")
    Ap, Bp, Cp, Dp = P.A, P.B, P.C, P.D
    Ac, Bc, Cc, Dc = K.A, K.B, K.C, K.D
    loop = np.eye(m) + Dc @ Dp
    if np.linalg.cond(loop) > 1e12:
        raise ModelError("closed_loop_ilc: I + D_c D_p is singular: the loop is ill-posed")
    M = np.linalg.inv(loop)
    n_p, n_c = P.n_states, K.n_states
    Ku = M @ np.hstack([-Dc @ Cp, Cc])  # x -> u
    Cy = np.hstack([Cp, np.zeros((p, n_c))]) + Dp @ Ku  # x -> y
    Bpad = np.vstack([Bp, np.zeros((n_c, m))])
    Bcpad = np.vstack([np.zeros((n_p, p)), Bc])
    A = np.block([[Ap, np.zeros((n_p, n_c))], [np.zeros((n_c, n_p)), Ac]]) + Bpad @ Ku - Bcpad @ Cy
    Bf = Bpad @ M - Bcpad @ (Dp @ M)
    Br = Bpad @ (M @ Dc) + Bcpad @ (np.eye(p) - Dp @ M @ Dc)
    states = [f"plant.{s}" for s in P.state_names] + [f"controller.{s}" for s in K.state_names]
    f_names = P.input_names
    if at == "reference":  # f enters as r does: u = M(... + D_c (r + f))
        Bf, f_names = Br, ilc_signal_names("reference", P.input_names, P.output_names)
        gains = {"y": Dp @ M @ Dc, "u": M @ Dc, "u_controller": M @ Dc}
    else:
        gains = {"y": Dp @ M, "u": M, "u_controller": M - np.eye(m)}
    kw = {"state_names": states, "input_names": f_names}
    total = {"output_names": P.input_names}
    own = {"output_names": [f"{name}_controller" for name in P.input_names]}
    f_models = {
        "y": LinearModel(A, Bf, Cy, gains["y"], P.dt, output_names=P.output_names, **kw),
        "u": LinearModel(A, Bf, Ku, gains["u"], P.dt, **total, **kw),
        "u_controller": LinearModel(A, Bf, Ku, gains["u_controller"], P.dt, **own, **kw),
    }
    r_gains = {"y": (Cy, Dp @ M @ Dc), "u": (Ku, M @ Dc), "u_controller": (Ku, M @ Dc)}
    N = r.shape[1]
    responses = {}
    for name, model in f_models.items():
        delays = model.relative_degrees
        held = np.hstack([r, np.repeat(r[:, -1:], max(delays), axis=1)])
        C, D = r_gains[name]
        _, full = LinearModel(A, Br, C, D, P.dt).simulate(held)
        responses[name] = np.vstack([full[i, d : d + N] for i, d in enumerate(delays)])
    logged = {name: (f_models[name], responses[name]) for name in ("u", "u_controller")}
    return ClosedLoopILC(model=f_models["y"], offset=responses["y"], signal_models=logged)
