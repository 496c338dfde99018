"""The paper's claims, each on the trajectory the paper makes it for, beside its own figure.

The paper (Section IV) states different
things for its two trajectories:

- **Trajectory I, the sinusoid** (Table III, simulation, gradient ILC): the
  error norm falls at every trial ("monotonic convergence": 1.92, 1.38,
  0.332, 0.309 in θ and 1.93, 1.38, 0.331, 0.303 in φ at trials 1, 3, 6,
  16), every ILC trial is below the PID
  alone (2.82), and by trial 16 the error is 2.82 / 0.309 = 9.1 times (θ) and
  2.82 / 0.303 = 9.3 times (φ) below the PID.
- **Trajectory II, the step** (Section IV-A, Fig. 8, experimental, gradient
  ILC): "monotonic convergence ... from 1.315 at first iteration to the value
  of 0.548 at the 6th iteration" (2.4 times), with "slight fluctuation after
  the 6th iteration"; and for optimal-gain ILC (Section IV-B, Table IV):
  "converged below the baseline value after the 2nd iteration".
- **Any trajectory** (Section III, eq 44): optimal-gain ILC converges
  monotonically, ``‖e_{k+1}‖ < ‖e_k‖`` unless ``e_k = 0`` (on the model).

Each claim is checked on roll φ and pitch θ separately, on our simulated
bench, and cites the paper's figure of that channel; our trial 1 runs the PID
alone (the paper's first iteration already learns), so a "trial k" of ours is
one update behind the paper's. Our figures are printed as the table prints
them (:func:`rad`), each with the trial it is of, so that every one can be
found in the table or the convergence figure.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ilc_opt import History

__all__ = ["PAPER_CLAIMS", "ClaimCheck", "PaperClaim", "check_claims", "claim_lines", "rad"]

#: Channels the paper reports: roll φ and pitch θ (the first two outputs).
CHANNELS = (0, 1)
LABELS = {0: "roll φ", 1: "pitch θ"}


def rad(value: float) -> str:
    """An error norm as the study tables print it: 4 decimals, scientific once that no
    longer fits (the same digits in the table, the notes and the claims)."""
    return f"{value:.4f}" if abs(value) < 1e4 else f"{value:.3e}"


@dataclass(frozen=True)
class PaperClaim:
    """One statement of the paper, for one law on one trajectory.

    Attributes
    ----------
    trajectory, law, key : str
        Where it applies; ``key`` names it in ``results.json``
        (``"<law>.<channel>.<key>"``).
    statement : str
        What it says, in words.
    paper : str or dict of int to str
        The paper's own figure and where it is; per channel (``0`` roll φ,
        ``1`` pitch θ) where the paper gives one for each.
    check : callable
        ``check(norms, pid, channel) -> (holds, ours)``: ``norms`` the law's
        error norms of the channel per trial, ``pid`` the PID's.
    """

    trajectory: str
    law: str
    key: str
    statement: str
    paper: str | dict[int, str]
    check: Callable[[np.ndarray, float, int], tuple[bool, str]]

    def paper_for(self, channel: int) -> str:
        """The paper's figure for ``channel`` (the one text when it gives one for all)."""
        return self.paper if isinstance(self.paper, str) else self.paper[channel]


@dataclass(frozen=True)
class ClaimCheck:
    """A claim checked on one channel: whether it holds, and our figure."""

    claim: PaperClaim
    channel: str
    label: str
    holds: bool
    ours: str
    paper: str = ""


def _monotone(norms: np.ndarray, pid: float, channel: int, last: int | None = None):
    e = norms[:last]
    steps = np.diff(e)
    rise = float(np.max(steps, initial=0.0))
    how = "falls at every trial"
    if rise > 0:
        k = int(np.argmax(steps)) + 2
        how = f"rises by up to {rad(rise)} rad (trial {k - 1} → {k})"
    return rise <= 0, f"{rad(e[0])} → {rad(e[-1])} rad from trial 1 to {len(e)}, {how}"


def _below_pid(norms: np.ndarray, pid: float, channel: int):
    later = norms[1:]
    if not later.size:
        return False, f"no trial after the first, PID {rad(pid)} rad"
    k = int(np.argmax(later)) + 2
    ours = f"worst of trials 2-{len(norms)} {rad(later.max())} rad (trial {k}), PID {rad(pid)}"
    return bool(later.max() < pid), ours


#: The paper's Table III at trial 16: PID 2.82, gradient ILC 0.303 (φ) and 0.309 (θ).
TABLE_III_RATIO = {0: 2.82 / 0.303, 1: 2.82 / 0.309}
#: Fig. 8: 1.315 at the first iteration, 0.548 at the 6th.
FIG_8_RATIO = 1.315 / 0.548


def _ratio_to_pid(norms: np.ndarray, pid: float, channel: int):
    ratio = pid / norms[-1]
    return bool(ratio >= TABLE_III_RATIO[channel]), (
        f"PID {rad(pid)} → {rad(norms[-1])} rad at trial {len(norms)}, {ratio:.3g}× below"
    )


def _ratio_by_six(norms: np.ndarray, pid: float, channel: int):
    k = min(6, len(norms))
    ratio = norms[0] / norms[k - 1]
    ours = f"{rad(norms[0])} → {rad(norms[k - 1])} rad from trial 1 to {k}, {ratio:.3g}×"
    return bool(ratio >= FIG_8_RATIO), ours


def _eq_44(trajectory: str) -> PaperClaim:
    """Monotone convergence of the optimal-gain law: the theory holds for any reference."""
    return PaperClaim(
        trajectory,
        "optimal_gain",
        "monotone",
        "error falls at every trial",
        "Section III, eq 44: ‖e_k+1‖ < ‖e_k‖ unless e_k = 0 (theory, on the model)",
        _monotone,
    )


#: Every claim checked, in the order printed.
PAPER_CLAIMS = (
    PaperClaim(
        "sine",
        "gradient",
        "monotone",
        "error falls at every trial",
        {
            0: "Table III: φ 1.93, 1.38, 0.331, 0.303 at trials 1, 3, 6, 16",
            1: "Table III: θ 1.92, 1.38, 0.332, 0.309 at trials 1, 3, 6, 16",
        },
        _monotone,
    ),
    PaperClaim(
        "sine",
        "gradient",
        "below_pid_from_trial_2",
        "every ILC trial below the PID alone",
        "Table III: PID 2.82, every ILC trial 1.93 or less",
        _below_pid,
    ),
    PaperClaim(
        "sine",
        "gradient",
        "ratio_by_last",
        "ends at least as far below the PID as in Table III",
        {
            0: "Table III: PID 2.82 → φ 0.303 at trial 16, 9.3×",
            1: "Table III: PID 2.82 → θ 0.309 at trial 16, 9.1×",
        },
        _ratio_to_pid,
    ),
    _eq_44("sine"),
    PaperClaim(
        "step",
        "gradient",
        "monotone_to_trial_6",
        "error falls at every trial up to the 6th",
        "Fig. 8 (experiment): monotonic from the 1st to the 6th iteration",
        lambda n, p, c: _monotone(n, p, c, last=6),
    ),
    PaperClaim(
        "step",
        "gradient",
        "ratio_by_trial_6",
        "6th trial at least 2.40× below the 1st, as in Fig. 8",
        "Fig. 8 (experiment): 1.315 → 0.548 by the 6th iteration, 2.40×",
        _ratio_by_six,
    ),
    PaperClaim(
        "step",
        "optimal_gain",
        "below_pid_from_trial_2",
        "every trial from the 2nd below the PID",
        "Section IV-B, Table IV (experiment): PID 3.392, ILC 1.277 → 0.534 by iteration 10",
        _below_pid,
    ),
    _eq_44("step"),
)


def _checks(laws: dict[str, History], pid: History, trajectory: str) -> list[ClaimCheck]:
    out = []
    pid_norms = pid.channel_error_norms[0]
    for claim in PAPER_CLAIMS:
        hist = laws.get(claim.law)
        if claim.trajectory != trajectory or hist is None:
            continue
        for i in CHANNELS:
            holds, ours = claim.check(hist.channel_error_norms[:, i], float(pid_norms[i]), i)
            name, paper = hist.output_names[i], claim.paper_for(i)
            out.append(ClaimCheck(claim, name, LABELS[i], bool(holds), ours, paper))
    return out


def check_claims(result, trajectory: str = "sine", laws=None) -> dict[str, bool]:
    """The paper's claims for ``trajectory`` (those it states for it), per law and channel.

    Parameters
    ----------
    result : StudyResult
        The study's histories.
    trajectory : str
        ``"sine"`` or ``"step"``.
    laws : sequence of str, optional
        Only these laws' claims.

    Returns
    -------
    dict of str to bool
        ``"<law>.<channel>.<key>"`` → holds.
    """
    runs = {k: h for k, h in result.laws[trajectory].items() if laws is None or k in laws}
    return {
        f"{c.claim.law}.{c.channel}.{c.claim.key}": c.holds
        for c in _checks(runs, result.pid[trajectory], trajectory)
    }


def claim_lines(result, trajectory: str) -> list[str]:
    """Each claim with our figure beside the paper's, then a one-line verdict."""
    checks = _checks(result.laws[trajectory], result.pid[trajectory], trajectory)
    if not checks:
        return [f"verdict on {trajectory}: the paper states no claim for the laws run"]
    lines = [f"the paper's claims on {trajectory}, checked on our simulated bench:"]
    for c in checks:
        lines.append(
            f"  [{'holds' if c.holds else 'fails'}] {c.claim.law}, {c.label}: {c.claim.statement}; "
            f"ours {c.ours}; paper {c.paper}"
        )
    failed = [c for c in checks if not c.holds]
    held = f"{len(checks) - len(failed)} of the paper's {len(checks)} claims hold on our bench"
    if not failed:
        return [*lines, f"verdict on {trajectory}: all {len(checks)} of the paper's claims hold"]
    what = "; ".join(
        f"{c.claim.law}, {c.label}: {c.claim.statement} (ours {c.ours})" for c in failed
    )
    return [*lines, f"verdict on {trajectory}: {held}; not: {what}"]
