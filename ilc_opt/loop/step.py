"""The one trial step: what happens between two trials of ILC.

:func:`trial_step` is the rule both drivers of the loop follow —
:func:`~ilc_opt.run_trials`, which holds its plant and trials in memory, and
``ilc-opt step`` (:meth:`Experiment.step <ilc_opt.experiment.Experiment.step>`),
which reads them from its store — so the two give the same next input, bit
for bit, for the same law, trials and guard. After trial ``k``:

1. the divergence guard (:meth:`DivergenceGuard.decide
   <ilc_opt.loop.guard.DivergenceGuard.decide>`) decides from the error norms
   so far: go on from trial ``k``, fall back to the best trial ``j`` with a
   smaller step scale ``s``, or stop;
2. the probe experiments the law asks for (:meth:`Law.probe
   <ilc_opt.Law.probe>`) are run around trial ``j``;
3. the law updates from trial ``j``: ``L(u_j)`` from ``u_j``,
   ``e_j = r − y_j``, ``y_j``, the logged signals and the probes' outputs; the
   next input is refused unless it has the shape of ``u_j`` and is finite;
4. the step is scaled (:func:`~ilc_opt.loop.guard.scaled_step`):
   ``u_{k+1} = u_j + s (L(u_j) − u_j)``, with ``j = k`` and ``s = 1`` until the
   guard first acts (and always without a guard).

The law, its guard and the trials are the caller's: the runner passes its
plant's logged signals and runs the probes at once (``run_probe``); an
experiment passes its recorded logs, and writes the input of a probe the law
asks for instead, resuming the step with its outputs when they are measured.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ilc_opt._checks import check_finite
from ilc_opt.errors import DimensionError
from ilc_opt.laws.base import Law, UpdateResult
from ilc_opt.loop.guard import DivergenceGuard, GuardDecision, scaled_step

__all__ = ["Trial", "TrialStep", "trial_step"]


@dataclass(frozen=True)
class Trial:
    """A recorded trial a step may start from.

    Attributes
    ----------
    u : ndarray, shape (m, N)
        Its input.
    y : ndarray, shape (p, N)
        Its measured outputs (on the samples of the reference).
    signals : dict of str to ndarray
        The plant's logged signals (``TrialData.signals``); empty when none
        were recorded (an experiment's logs hold outputs only).
    """

    u: np.ndarray
    y: np.ndarray
    signals: Mapping[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class TrialStep:
    """What :func:`trial_step` decided and computed after one trial.

    Attributes
    ----------
    next_input : ndarray of shape (m, N), or None
        The next trial's input; ``None`` when the guard stopped the run or a
        probe experiment is awaited (``probe_input``).
    update : UpdateResult or None
        The law's result ``L(u_j)`` (before the step scale), ``None`` when no
        update was made.
    base_trial : int
        The trial ``j`` the update started from (1-based).
    scale : float
        The step scale ``s`` of this update, and of the next ones until the
        guard acts again.
    decision : GuardDecision or None
        The guard's decision after this trial; ``None`` without a guard, or
        when it was taken before (a step resumed after its probes).
    probes : tuple of ndarray
        The outputs of the probe experiments of this update, in order (those
        given and those run).
    probe_input : ndarray of shape (m, N), or None
        The input of the probe experiment the law asks for next, when no
        ``run_probe`` was given to run it: the step is to be resumed with its
        outputs.
    """

    next_input: np.ndarray | None
    update: UpdateResult | None
    base_trial: int
    scale: float
    decision: GuardDecision | None = None
    probes: tuple[np.ndarray, ...] = ()
    probe_input: np.ndarray | None = None

    @property
    def stopped(self) -> bool:
        """The guard (``action="stop"``) ended the run: no update, no next input."""
        return self.decision is not None and self.decision.stop

    @property
    def message(self) -> str | None:
        """Why the run stopped, or ``None``."""
        return self.decision.message if self.stopped else None


def trial_step(
    law: Law | Callable[[], Law],
    reference: np.ndarray,
    error_norms: Sequence[float],
    trial: Callable[[int], Trial],
    *,
    guard: DivergenceGuard | None = None,
    scale: float = 1.0,
    base_trial: int | None = None,
    probes: Sequence[np.ndarray] = (),
    run_probe: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> TrialStep:
    """Decide and compute what follows trial ``k = len(error_norms)`` (see the module).

    Parameters
    ----------
    law : Law, or a callable returning one
        The update law (:func:`~ilc_opt.laws.wrapper.as_law` for a law of the
        protocol alone); a callable is called only when an update is due
        (an experiment rebuilds its law from its store, not when it stops).
    reference : ndarray, shape (p, N)
        The target ``r``; the error of trial ``j`` is ``e_j = r − y_j``.
    error_norms : sequence of float
        ``‖e_i‖`` of every trial so far, trial ``k`` last (read by the guard).
    trial : callable
        ``trial(j)`` is the :class:`Trial` ``j`` (1-based, ``j ≤ k``).
    guard : DivergenceGuard, optional
        The divergence guard; without one the update starts from trial ``k``
        with the step scale ``scale``.
    scale : float
        The step scale ``s`` so far (1 until the guard first acts).
    base_trial : int, optional
        The trial to start from when the guard decided before (a step
        resumed with the outputs of its probes): the guard is not asked again,
        ``scale`` is the one it chose.
    probes : sequence of ndarray, each (p, N)
        The outputs of the probes of this update run so far.
    run_probe : callable, optional
        ``run_probe(v, K)`` runs probe ``K`` with input ``v`` and returns its
        outputs ``(p, N)``; without it the step returns at the first probe
        the law asks for (``probe_input``).

    Returns
    -------
    TrialStep
        With ``next_input = u_j + s (L(u_j) − u_j)``, or the probe awaited, or
        the guard's stop.

    Raises
    ------
    DimensionError
        When the law's next input is not shaped as ``u_j``.
    NonFiniteError
        When the law's next input or a probe input holds NaN or inf.
    ILCError
        Any error of the law, unchanged (the driver adds where it happened).
    """
    k, decision = len(error_norms), None
    if base_trial is None:
        base_trial = k
        if guard is not None:
            decision = guard.decide(error_norms, scale)
            if decision.stop:
                return TrialStep(None, None, k, scale, decision)
            base_trial, scale = decision.base_trial, decision.scale
    base = trial(base_trial)
    law = law if isinstance(law, Law) else law()
    outputs = [np.asarray(y, dtype=float) for y in probes]
    e = reference - base.y
    if law.needs_probes:  # the experiments the law asks for, before its update
        while (v := law.probe(base.u, e, base.y, outputs)) is not None:
            v = np.asarray(v, dtype=float)
            check_finite(v, "probe input")
            if run_probe is None:
                return TrialStep(None, None, base_trial, scale, decision, tuple(outputs), v)
            outputs.append(run_probe(v, len(outputs) + 1))
    asked = outputs if law.needs_probes else None
    result = law.update(base.u, e, y=base.y, signals=base.signals, probes=asked)
    u_law = np.asarray(result.u, dtype=float)
    what = f"next input after trial {k} ({law.name})"
    if u_law.shape != base.u.shape:
        raise DimensionError(f"{what}: expected shape {base.u.shape}, got {u_law.shape}")
    check_finite(u_law, what)
    u_next = scaled_step(base.u, u_law, scale)
    return TrialStep(u_next, result, base_trial, scale, decision, tuple(outputs))
