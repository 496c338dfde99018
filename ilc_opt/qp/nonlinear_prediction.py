"""Predicting the next trial of a constrained law with a nonlinear model.

The QP-based laws bound the *predicted* signals of the next trial. With the
linear model alone that prediction is ``s_k + G_s Δu``; far from the
operating point it misses, and a bound kept on the prediction is passed on
the plant. :class:`NonlinearPrediction` predicts with a nonlinear simulation
instead and poses the QP as a sequence of QPs (SQP), each linearised along
the trial predicted for the current iterate, until the linear and the
nonlinear predictions of the constrained signals agree.
"""

from __future__ import annotations

from typing import Any

from ilc_opt._checks import positive_float, positive_int
from ilc_opt.errors import ModelError, ParameterError
from ilc_opt.plants.adapter import as_plant

__all__ = ["NonlinearPrediction"]

#: Signals whose linearisation along a trial a :class:`~ilc_opt.SimulatedPlant`
#: gives (``linear_model_along(signals, output)``), besides the outputs ``"y"``.
LINEARIZABLE = ("u_total",)


class NonlinearPrediction:
    """Predict the next trial by simulating a nonlinear model: sequential QPs.

    Given the measured trial ``k`` (input ``u_k``, outputs ``y_k``, signals
    ``s_k``) and the model's simulation ``S(u)`` of a trial with input ``u``,
    the prediction of the next trial keeps the measured-trial correction::

        ŝ(u) = s_k + S_s(u) − S_s(u_k),      ŷ(u) = y_k + S_y(u) − S_y(u_k),

    so model error in the free response does not accumulate. A constrained
    law then solves, from ``ū_0 = u_k``, for ``j = 0, 1, ...``::

        u_{j+1} = argmin_u  J(u)   s.t.  bounds on ŝ(ū_j) + G_s(ū_j) (u − ū_j)
                                         and    ŷ(ū_j) + G_y(ū_j) (u − ū_j),
        ū_{j+1} = u_{j+1},

    where ``G_s(ū)``, ``G_y(ū)`` are the lifted linearisations of the model
    along the simulated trial ``S(ū)`` (``linear_model_along``, exact CasADi
    Jacobians; the law's cost uses ``G_y(ū)`` too). It stops when the linear
    prediction of the constrained rows at ``u_{j+1}`` agrees with the
    simulation ``ŝ(u_{j+1})`` and the simulation keeps every bound (rate
    limits included), both to ``tol`` relative to each bound's band
    (``upper − lower``). On a plant that is the model (a simulation study)
    the next trial's measured signals are then ``ŝ(u_{j+1})``: the bounds hold
    on the plant, not only on the prediction.

    Parameters
    ----------
    plant : SimulatedPlant
        The nonlinear model, as a plant: ``run(u)`` simulates a trial and
        ``linear_model_along(signals, output)`` linearises along it (outputs
        ``"y"`` and the signals in :data:`LINEARIZABLE`). In a simulation study
        this is the simulated plant itself; on a real rig, a
        :class:`~ilc_opt.SimulatedPlant` of its model.
    max_iterations : int
        QPs per update at most (default 50). An update that has not converged
        by then returns the last iterate and says so in ``info["prediction"]``
        and in a warning.
    tol : float
        Agreement and feasibility tolerance, relative to each bound's band
        (default 1e-7; for the Hummingbird's ``Ω²`` band that is about
        0.08 (rad/s)², under 4e-4 rad/s at the lowest rotor speed).

    Notes
    -----
    Each iteration costs one simulated trial, one linearisation along it and
    one QP. The QPs are those of the law with the model replaced by a
    time-varying one, so their sparsity (states as variables) is the same.
    """

    def __init__(self, plant: Any, *, max_iterations: int = 50, tol: float = 1e-7) -> None:
        plant = as_plant(plant)
        if not plant.can_linearise:
            raise ModelError(
                f"NonlinearPrediction: expected a plant with run() and linear_model_along() "
                f"(a SimulatedPlant), got {type(plant).__name__}, whose can_linearise is False"
            )
        self.plant = plant
        self.max_iterations = positive_int(max_iterations, "max_iterations")
        self.tol = positive_float(tol, "tol")

    def check(self, signals: tuple[str, ...], n_inputs: int, n_outputs: int) -> None:
        """Refuse constraints on signals the plant cannot linearise, or a plant of other size.

        Parameters
        ----------
        signals : tuple of str
            The signals the law's constraints name.
        n_inputs, n_outputs : int
            The law's model's sizes.

        Raises
        ------
        ParameterError
            Naming the signals that cannot be predicted and those that can.
        ModelError
            When the plant's sizes differ from the law's model.
        """
        bad = sorted(set(signals) - set(LINEARIZABLE))
        if bad:
            raise ParameterError(
                f"NonlinearPrediction: cannot linearise signals {bad} along a trial; "
                f"it predicts the outputs and {list(LINEARIZABLE)}"
            )
        sizes = (self.plant.n_inputs, self.plant.n_outputs)
        if sizes != (n_inputs, n_outputs):
            raise ModelError(
                f"NonlinearPrediction: the plant has (inputs, outputs) = {sizes}, the law's "
                f"model ({n_inputs}, {n_outputs})"
            )

    def simulate(self, u: Any):
        """The model's trial for input ``u``: a :class:`~ilc_opt.TrialData`.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The ILC input.
        """
        return self.plant.run(u)

    def along(self, trial: Any, output: str):
        """The model linearised along a simulated trial, to ``"y"`` or a signal.

        Parameters
        ----------
        trial : TrialData
            What :meth:`simulate` returned.
        output : str
            ``"y"`` or a name in :data:`LINEARIZABLE`.

        Returns
        -------
        LinearModel
            Time-varying, from the ILC signal to ``output``.
        """
        return self.plant.linear_model_along(trial.signals, output)
