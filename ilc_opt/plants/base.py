"""The :class:`Plant` base, what one trial returns (:class:`TrialData`), and the one trial check.

:class:`Plant` owns every trait a runner or a law reads of a plant, each
with its default, so a caller asks the plant and never guesses: a subclass
sets ``n_inputs`` and ``n_outputs`` and implements :meth:`Plant.run`; the
rest it overrides only where its default is wrong. :meth:`Plant.trial` runs
one trial and checks it, the same way for every plant: the runner's trials
and probe experiments go through it. A user's object that is not a
:class:`Plant` is adapted by :func:`~ilc_opt.as_plant`
(``ilc_opt.plants.adapter``).
"""

from __future__ import annotations

from abc import ABCMeta, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ilc_opt._checks import as_signal, check_finite
from ilc_opt.errors import DimensionError, ModelError, NonFiniteError

if TYPE_CHECKING:  # pragma: no cover
    from ilc_opt.systems.linear import LinearModel

__all__ = ["PLANT_TRAITS", "Plant", "TrialData"]

#: The traits of :class:`Plant` that have a default (``n_inputs`` and
#: ``n_outputs`` have none): what :func:`~ilc_opt.as_plant` reads of a user's
#: object and what a plant that wraps another passes on.
PLANT_TRAITS = (
    "relative_degree",
    "dt",
    "input_names",
    "output_names",
    "signal_names",
    "supports_probes",
    "time_varying",
    "can_linearise",
)


@dataclass(frozen=True)
class TrialData:
    """What one trial returns.

    Attributes
    ----------
    y : ndarray, shape (p, N)
        The outputs on the ILC time grid (``y(r) ... y(N-1+r)``).
    signals : dict of str to ndarray
        Logged signals, each shaped ``(k, N)`` (one column per input sample).
    """

    y: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)

    def checked(self, shape: tuple[int, int], what: str = "trial") -> TrialData:
        """This trial with its outputs as floats, refused unless shaped ``shape`` and finite.

        The one check of what a plant (or a rig's log) returns before ILC
        learns from it.

        Parameters
        ----------
        shape : tuple of int
            ``(p, N)``: the plant's outputs and the trial's samples.
        what : str
            Names the experiment in the messages (``"trial 3"``, ``"trial 3,
            probe 1"``).

        Returns
        -------
        TrialData
            ``y`` as a float array; ``signals`` as given.

        Raises
        ------
        DimensionError
            When ``y`` is not shaped ``shape``.
        NonFiniteError
            When ``y`` holds NaN or inf.
        """
        y = np.asarray(self.y, dtype=float)
        if y.shape != tuple(shape):
            raise DimensionError(f"{what}: expected plant outputs of shape {shape}, got {y.shape}")
        try:
            check_finite(y, f"{what} outputs")
        except NonFiniteError as exc:
            raise NonFiniteError(f"{exc}; stopping instead of learning from it") from None
        return self if y is self.y else TrialData(y=y, signals=self.signals)


class Plant(metaclass=ABCMeta):  # an ABC (not "Bases: abc.ABC" in the docs)
    """Base of the plants: what runs one trial, and every trait read of it, with its default.

    A subclass sets ``n_inputs`` and ``n_outputs`` and implements
    :meth:`run`; each other trait below is a class attribute holding its
    default, which a subclass overrides (as a class attribute, an instance
    attribute or a property) where it differs. A plant that wraps another
    passes on every trait of the wrapped one (:class:`~ilc_opt.PerturbedPlant`).

    Attributes
    ----------
    n_inputs, n_outputs : int
        ``m`` and ``p``: the rows of ``u`` and of ``y``. No default.
    relative_degree : int or tuple of int
        Which samples :meth:`run` reports: ``y(r) ... y(N-1+r)``; one delay per
        output when they differ (output ``i`` on ``y_i(r_i) ... y_i(N-1+r_i)``).
        Default ``1`` (a sampled plant: ``u(0)`` first moves ``y(1)``).
    dt : float or None
        The sample time, s; default ``None`` (not known: laws with a sample
        time of their own do not compare it).
    input_names, output_names : tuple of str
        Names of the channels of ``u`` and ``y`` (for the history and its
        plots); default ``()`` (unnamed).
    signal_names : tuple of str or None
        The signals :meth:`run` logs (the keys of ``TrialData.signals``);
        default ``None``: not declared, so a law that constrains a logged
        signal cannot refuse a missing one before the first trial (its first
        update names what is missing).
    supports_probes : bool
        The plant can run extra experiments between trials (the probes of a
        model-free law); default ``True``. A rig where each trial costs a
        reset says ``False``, and such laws are refused before any trial.
    time_varying : bool
        The plant's dynamics change along the trial (a time-varying
        :class:`~ilc_opt.LinearModel`); default ``False``.
    can_linearise : bool
        :meth:`linear_model_along` linearises the plant along a measured
        trial (what :class:`~ilc_opt.RelinearizedLaw` and
        :class:`~ilc_opt.NonlinearPrediction` need); default ``False``.
    """

    n_inputs: int
    n_outputs: int
    relative_degree: int | tuple[int, ...] = 1
    dt: float | None = None
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    signal_names: tuple[str, ...] | None = None
    supports_probes: bool = True
    time_varying: bool = False
    can_linearise: bool = False

    @abstractmethod
    def run(self, u: Any) -> TrialData:
        """Run one trial with ILC input ``u`` and return its outputs and logs.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The ILC input ``u(0) ... u(N-1)`` of the trial.

        Returns
        -------
        TrialData
            The outputs ``y(r) ... y(N-1+r)``, shape ``(p, N)``, and the
            logged signals, each ``(k, N)``.
        """

    def trial(self, u: Any, N: int | None = None, *, what: str = "trial") -> TrialData:
        """:meth:`run` with its input and outputs checked: how a runner runs a trial.

        ``u`` is checked as a finite ``(m, N)`` array (1-D when ``m = 1``)
        before :meth:`run` gets it, and the outputs as finite and shaped
        ``(p, N)`` after (:meth:`TrialData.checked`). :func:`~ilc_opt.run_trials`
        runs every trial and every probe experiment this way.

        Parameters
        ----------
        u : array_like, shape (m, N)
            The ILC input.
        N : int, optional
            The samples ``u`` must have; any by default.
        what : str
            Names the experiment in the messages.

        Returns
        -------
        TrialData
            What :meth:`run` returned, its outputs as a float array.

        Raises
        ------
        DimensionError
            When ``u`` or the outputs are not shaped as above.
        NonFiniteError
            When ``u`` or the outputs hold NaN or inf.
        """
        u = as_signal(u, self.n_inputs, N, f"{what} input")
        data = self.run(u)
        if not isinstance(data, TrialData):  # a user's plant returning its own record
            data = TrialData(y=data.y, signals=data.signals)
        return data.checked((self.n_outputs, u.shape[1]), what)

    def linear_model(self, output: str = "y") -> LinearModel | None:
        """The plant's linear model at its operating point; ``None`` (the default): none.

        Parameters
        ----------
        output : str
            ``"y"`` for the outputs, or a signal the plant models.

        Returns
        -------
        LinearModel or None
            ``None`` for a plant without one (a law that would start from it
            then starts without a model).
        """
        return None

    def linear_model_along(self, signals: dict[str, np.ndarray], output: str = "y") -> LinearModel:
        """The plant linearised along a measured trial (when ``can_linearise``).

        Parameters
        ----------
        signals : dict of str to ndarray
            The logged signals of a trial of this plant.
        output : str
            ``"y"`` for the outputs, or a signal the plant linearises.

        Raises
        ------
        ModelError
            Always, here: a plant whose ``can_linearise`` is false has none.
        """
        raise ModelError(
            f"{type(self).__name__}: expected a plant with linear_model_along() "
            f"(can_linearise = True), got one without"
        )
