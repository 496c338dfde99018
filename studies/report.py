"""What the Hummingbird studies measure and print: rotor commands, claims, tables, results.

Every measure is taken on the nonlinear bench's logged signals
(:func:`~ilc_opt.studies.hummingbird_setup.bench`), trial by trial.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict

import numpy as np

from ilc_opt import History
from ilc_opt.models.hummingbird import HummingbirdParams, rotor_speeds

from .claims import check_claims, rad
from .hummingbird_setup import CONSTRAINED_LAWS, StudyResult
from .provenance import write_results

__all__ = [
    "check_claims",
    "clipping_line",
    "commanded_rotor_speeds",
    "limit_claims",
    "limit_report",
    "results_dict",
    "saturated_samples",
    "table",
    "write_results",
]


def saturation_fraction(history: History) -> np.ndarray:
    """Per trial, the fraction of samples where the actuator changed the command."""
    return saturated_samples(history) / history.outputs.shape[2]


def saturated_samples(history: History) -> np.ndarray:
    """Per trial, the number of samples where the rotors clipped the command."""
    diff = np.abs(history.signals["u_applied"] - history.signals["u_total"])
    return np.sum(np.any(diff > 1e-9, axis=1), axis=1)


def commanded_rotor_speeds(history: History) -> np.ndarray:
    """Rotor speeds the total torque command asks for, ``(trials, 4, N)`` (before clipping;
    a demand for reverse thrust is negative, see ``rotor_speeds``)."""
    return np.stack([rotor_speeds(u) for u in history.signals["u_total"]])


def rotor_slew(history: History) -> np.ndarray:
    """Per trial, the largest ``|Ωi(t+1) − Ωi(t)|`` of the commanded rotor speeds, rad/s."""
    w = commanded_rotor_speeds(history)
    return np.abs(np.diff(w, axis=2)).max(axis=(1, 2))


#: Relative tolerance of the limit claims: commanded speeds within
#: ``[Ω_min, Ω_max]`` and slews within the slew limit, to 0.5 %.
LIMIT_TOL = 0.005
#: Relative tolerance of the ``monotone`` claim of :func:`limit_claims`: once
#: converged, the constrained law's error moves by about 1e-8 relative from trial
#: to trial (the sequential QPs stop at a tolerance of 1e-7 of each bound's band).
MONOTONE_RTOL = 1e-6


def rotor_reversals(history: History, threshold: float = 7.5) -> np.ndarray:
    """Per trial, how often a commanded rotor speed turns round: ``ΔΩ(t) ΔΩ(t+1) < 0`` with
    both changes above ``threshold`` rad/s (5 % of the 150 rad/s slew limit), summed
    over the rotors. A command that zig-zags from sample to sample turns at every one."""
    d = np.diff(commanded_rotor_speeds(history), axis=2)
    a, b = d[:, :, :-1], d[:, :, 1:]
    return np.sum((a * b < 0) & (np.abs(a) > threshold) & (np.abs(b) > threshold), axis=(1, 2))


def roll_pitch_norms(history: History) -> np.ndarray:
    """Per trial, the 2-norm of the roll and pitch errors together (rad)."""
    return np.hypot(history.channel_error_norms[:, 0], history.channel_error_norms[:, 1])


def limit_claims(
    result: StudyResult, trajectory: str, laws: Sequence[str] | None = None
) -> dict[str, bool]:
    """The rotor-limit claims for each law, as measured on the nonlinear bench.

    From the second trial on (the first runs the PID alone): ``within_limits``,
    every commanded rotor speed in ``[Ω_min, Ω_max]`` to :data:`LIMIT_TOL`;
    ``no_clipping``, no sample where the rotors changed the command;
    ``slew_kept``, every ``|Ωi(t+1) − Ωi(t)|`` within the setup's slew limit to
    :data:`LIMIT_TOL` (trivially true without one). Over all trials:
    ``monotone``, the error norm of all channels never grew by more than
    :data:`MONOTONE_RTOL` (relative); ``below_pid``, the last trial's
    roll+pitch error norm is below the PID alone's.
    :func:`limit_summary` prints how much the error norm of all channels grew.
    """
    params = HummingbirdParams()
    setup = result.setup
    pid = float(roll_pitch_norms(result.pid[trajectory])[0])
    out = {}
    for law, hist in result.laws[trajectory].items():
        if laws is not None and law not in laws:
            continue
        w = commanded_rotor_speeds(hist)[1:]
        rp = roll_pitch_norms(hist)
        slew = rotor_slew(hist)[1:]
        out[f"{law}.within_limits"] = bool(
            w.size == 0
            or (
                w.min() >= params.omega_min * (1 - LIMIT_TOL)
                and w.max() <= params.omega_max * (1 + LIMIT_TOL)
            )
        )
        out[f"{law}.no_clipping"] = bool(np.all(saturated_samples(hist)[1:] == 0))
        out[f"{law}.slew_kept"] = bool(
            setup.rotor_slew is None
            or slew.size == 0
            or slew.max() <= setup.rotor_slew * (1 + LIMIT_TOL)
        )
        e = hist.error_norms
        out[f"{law}.monotone"] = bool(np.all(np.diff(e) <= MONOTONE_RTOL * e[:-1]))
        out[f"{law}.below_pid"] = bool(rp[-1] < pid)
    return out


def limit_summary(result: StudyResult, trajectory: str, laws: Sequence[str]) -> list[str]:
    """Lines with each law's commanded rotor speeds, slew and clipping from trial 2, and its
    error norm over all channels (the table's column ``all``) at the first and last trial."""
    slew = result.setup.rotor_slew
    lines = [
        f"{trajectory}: rotor speeds commanded from trial 2 on (limits "
        f"{HummingbirdParams().omega_min:.1f} ... {HummingbirdParams().omega_max:.1f} rad/s, slew "
        f"limit {'none' if slew is None else f'{slew:g} rad/s per sample'}; claims: limits and "
        f"slew to {100 * LIMIT_TOL:g} %, monotone to {MONOTONE_RTOL:g} relative):"
    ]
    for law in laws:
        hist = result.laws[trajectory].get(law)
        if hist is None or hist.trials < 2:
            continue
        w = commanded_rotor_speeds(hist)[1:]
        e = hist.error_norms
        lines.append(
            f"  {law:<26} Ω {w.min():.2f} ... {w.max():.2f} rad/s, largest slew "
            f"{rotor_slew(hist)[1:].max():.2f} rad/s per sample, direction reversals in trial "
            f"{hist.trials}: {int(rotor_reversals(hist)[-1])}, clipped samples "
            f"{int(saturated_samples(hist)[1:].sum())} (column sat); ‖e‖ all {rad(e[0])} → "
            f"{rad(e[-1])} rad (trial 1 → {hist.trials}), largest rise between trials "
            f"{max(np.diff(e).max(), 0):.1e} rad"
        )
    return lines


def limit_report(result: StudyResult, trajectory: str, laws: Sequence[str]) -> list[str]:
    """:func:`limit_summary`'s lines and the line of the :func:`limit_claims` of ``laws``."""
    claims = format_claims(limit_claims(result, trajectory, laws))
    return [*limit_summary(result, trajectory, laws), claims]


def clipping_line(result: StudyResult, trajectory: str) -> str:
    """Per law, the most samples with the rotors clipped in one trial (the table's column
    ``sat``), and in which trial, or that they never clipped."""
    parts = []
    for law, hist in result.laws[trajectory].items():
        sat = saturated_samples(hist)
        k = int(np.argmax(sat)) + 1
        N = hist.outputs.shape[2]
        if sat[k - 1]:
            parts.append(f"{law} {sat[k - 1]} of {N} ({100 * sat[k - 1] / N:.1f} %, trial {k})")
        else:
            parts.append(f"{law} none")
    return f"{trajectory}: most samples with the rotors clipped in one trial: " + ", ".join(parts)


def format_claims(claims: dict[str, bool]) -> str:
    """``claims: a=yes, b=no, ...`` as the studies print them."""
    return "claims: " + ", ".join(f"{k}={'yes' if v else 'no'}" for k, v in claims.items())


def _cells(values) -> str:
    """The cells of the error norms, as :func:`~ilc_opt.studies.claims.rad` prints them."""
    return "".join(f"{rad(v):>10}" for v in values)


def table(result: StudyResult, trials: Sequence[int] = (1, 3, 6, 16)) -> str:
    """A text table shaped like the paper's Table III (error 2-norms, rad).

    One column per channel, and ``all``: the norm over all channels, which the divergence
    note under a law's rows speaks of. A law's rows are ``trials`` and the trials its note
    names (the divergence, the best trial before it, the last).
    """
    names = next(iter(result.pid.values())).output_names
    lines = []
    for traj, pid in result.pid.items():
        lines.append(
            f"Trajectory {traj}: ‖e‖₂ per channel and over all channels (all), rad; "
            f"sat = samples with rotors clipped"
        )
        head = f"  {'approach':<26}{'trial':>6}" + "".join(f"{n:>10}" for n in names)
        lines.append(head + f"{'all':>10}{'sat':>6}")
        row = pid.channel_error_norms[0]
        lines.append(f"  {'PID':<26}{'-':>6}" + _cells(row) + f"{rad(pid.error_norms[0]):>10}")
        for law, hist in result.laws[traj].items():
            shown = sorted({k for k in trials if k <= hist.trials} | set(noted_trials(hist)))
            sat = saturated_samples(hist)
            for j, k in enumerate(shown):
                label = law if j == 0 else ""
                row = hist.channel_error_norms[k - 1]
                total = rad(hist.error_norms[k - 1])
                lines.append(f"  {label:<26}{k:>6}{_cells(row)}{total:>10}{sat[k - 1]:>6d}")
            lines += [f"  {'':<26}↳ {note}" for note in law_notes(hist)]
        lines.append("")
    return "\n".join(lines)


#: Where the text on saturation and the laws that keep the limits is.
CONSTRAINTS_TUTORIAL = "docs/tutorials/constraints.md"


def diverged_at(history: History) -> int | None:
    """The trial from which the error diverged, or ``None``.

    By the rule of :class:`~ilc_opt.DivergenceGuard` (its default factor): the
    first trial ``k`` whose ``‖e_k‖`` exceeds ``factor`` times the smallest
    norm before it, provided the last trial is still above ``factor`` times
    the best (a law that came back is not reported as diverged).
    """
    from ilc_opt import DivergenceGuard

    guard, norms = DivergenceGuard(), list(history.error_norms)
    first = next((k for k in range(2, len(norms) + 1) if guard.decide(norms[:k]).diverged), None)
    if first is None or not norms[-1] > guard.factor * min(norms):
        return None
    return first


def noted_trials(history: History) -> list[int]:
    """The trials the report names for a law: the last; the divergence and the best trial
    before it (:func:`law_notes`); the trial with the most samples clipped
    (:func:`clipping_line`). The table shows each."""
    k = diverged_at(history)
    out = {history.trials} if history.trials else set()
    if k is not None:
        out |= {k, int(np.argmin(history.error_norms[: k - 1])) + 1}
    if history.trials and {"u_applied", "u_total"} <= set(history.signals):
        sat = saturated_samples(history)
        if sat.max() > 0:
            out.add(int(np.argmax(sat)) + 1)
    return sorted(out)


def law_notes(history: History) -> list[str]:
    """What a reader of the table must know about a law's run: divergence and saturation.

    Every number is one the table shows (the column ``all`` at a trial it lists) or the
    law's inputs figure (the commanded and applied rotor speeds of the last trial).
    """
    notes = []
    k = diverged_at(history)
    norms = history.error_norms
    if k is not None:
        best = int(np.argmin(norms[: k - 1])) + 1
        pid = "above" if norms[-1] > norms[0] else "still below"
        notes.append(
            f"diverged at trial {k}: ‖e‖ over all channels (column all) {rad(norms[best - 1])} "
            f"rad at trial {best} (its best before) → {rad(norms[-1])} rad at trial "
            f"{history.trials}, {pid} the PID alone's {rad(norms[0])} (trial 1)"
        )
    logged = {"u_applied", "u_total"} <= set(history.signals)
    clipped = int(saturated_samples(history)[-1]) if logged else 0
    if clipped:
        torque = float(np.abs(history.signals["u_total"][-1]).max())
        speed = float(np.abs(commanded_rotor_speeds(history)[-1]).max())
        params = HummingbirdParams()
        notes.append(
            f"saturates: in trial {history.trials} the rotors clip {clipped} of "
            f"{history.outputs.shape[2]} samples (column sat): the total torque command reaches "
            f"±{torque:.3g} N·m, and the rotor speeds it commands ±{speed:,.0f} rad/s, which "
            f"the rotors clip to {params.omega_min:.1f} ... {params.omega_max:.1f} rad/s "
            f"(commanded and applied: the law's inputs figure); its linear model knows no "
            f"limits, so the clipped bench no longer does what it predicts (laws that keep the "
            f"limits: {CONSTRAINTS_TUTORIAL})"
        )
    return notes


def roughness(u: np.ndarray) -> float:
    """``‖Δ_t u‖₂``: the 2-norm of the sample-to-sample change of a signal ``(m, N)``.

    Parameters
    ----------
    u : ndarray, shape (m, N)
        A signal, e.g. the ILC torque of a trial.
    """
    return float(np.linalg.norm(np.diff(np.asarray(u, dtype=float), axis=1)))


def _floats(values: np.ndarray) -> list[float | None]:
    return [None if np.isnan(v) else float(v) for v in values]


def results_dict(result: StudyResult, laws_for_claims: Sequence[str] | None = None) -> dict:
    """The JSON document written to ``results.json`` by every bench study."""
    setup = result.setup
    doc: dict = {
        "dt": setup.dt,
        "N": setup.N,
        "setup": asdict(setup),
        "rotor_slew_limit": setup.rotor_slew,
        "trajectories": {},
    }
    for traj, pid in result.pid.items():
        names = pid.output_names
        entry = {
            "pid": dict(zip(names, map(float, pid.channel_error_norms[0]), strict=True)),
            "laws": {},
        }
        for law, hist in result.laws[traj].items():
            rotors = commanded_rotor_speeds(hist)
            applied = hist.signals.get("rotor_speeds")
            entry["laws"][law] = {
                "error_norms": {
                    n: hist.channel_error_norms[:, i].tolist() for i, n in enumerate(names)
                },
                "total_error_norms": hist.error_norms.tolist(),
                "betas": _floats(hist.betas),
                "predicted_error_norms": _floats(hist.predicted_error_norms),
                "commanded_rotor_speed_max": rotors.max(axis=(1, 2)).tolist(),
                "commanded_rotor_speed_min": rotors.min(axis=(1, 2)).tolist(),
                "applied_rotor_speed_max": None
                if applied is None
                else applied.max(axis=(1, 2)).tolist(),
                "applied_rotor_speed_min": None
                if applied is None
                else applied.min(axis=(1, 2)).tolist(),
                "commanded_rotor_slew_max": rotor_slew(hist).tolist(),
                "commanded_rotor_reversals": rotor_reversals(hist).tolist(),
                "saturated_samples": saturated_samples(hist).tolist(),
                "diverged_at": diverged_at(hist),
                # per update, the QP backend that solved it (None: the law solves no QP)
                "qp_backend": hist.metadata.get("qp_backends"),
                "notes": law_notes(hist),
            }
        entry["claims"] = check_claims(result, traj, laws_for_claims)
        constrained = [law for law in CONSTRAINED_LAWS if law in result.laws[traj]]
        entry["limit_claims"] = limit_claims(result, traj, constrained)
        doc["trajectories"][traj] = entry
    return doc
