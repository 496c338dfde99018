"""What the study tables say under a law's rows: divergence and saturation, and figure style."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from ilc_opt import DivergenceGuard, History
from ilc_opt.loop.plots import LAW_STYLES, law_style
from ilc_opt.models.hummingbird import HummingbirdParams, rotor_speeds
from ilc_opt.studies.report import CONSTRAINTS_TUTORIAL, diverged_at, law_notes

N = 10


def history(norms, u_total=None, u_applied=None) -> History:
    """A History whose trial k has error norm norms[k] (one channel, flat error)."""
    norms = np.asarray(norms, dtype=float)
    trials = len(norms)
    errors = np.repeat(norms[:, None, None] / np.sqrt(3 * N), 3, axis=1) * np.ones((1, 3, N))
    signals = {}
    if u_total is not None:
        signals = {"u_total": u_total, "u_applied": u_applied}
    return History(
        inputs=np.zeros((trials, 3, N)),
        outputs=-errors,
        errors=errors,
        reference=np.zeros((3, N)),
        signals=signals,
        law="norm_optimal",
    )


@pytest.mark.parametrize(
    ("norms", "want"),
    [
        ([1.0, 2.0, 3.0], 2),  # grows at once and stays up
        ([1.0, 0.5, 0.55], None),  # 0.55 < 1.2 × 0.5: within the guard's factor
        ([1.0, 0.5, 0.7, 0.4], None),  # rose, then came back below its best
        ([1.0, 0.5, 0.4, 0.7], 4),  # rose after trial 3's best and stayed up
        ([1.0], None),
    ],
)
def test_diverged_at_follows_the_guards_rule(norms, want):
    h = history(norms)
    np.testing.assert_allclose(h.error_norms, norms, rtol=1e-12)
    assert diverged_at(h) == want
    if want is not None:  # independently: the first k with ‖e_k‖ > factor · min before it
        factor = DivergenceGuard().factor
        first = next(
            k for k in range(2, len(norms) + 1) if norms[k - 1] > factor * min(norms[: k - 1])
        )
        assert first == want
        assert law_notes(h)[0].startswith(f"diverged at trial {want}:")


def test_saturation_note_gives_the_torques_the_speeds_and_where_to_read():
    p = HummingbirdParams()
    hover = np.zeros((2, 3, N))
    total = hover.copy()
    total[1, 0, 3] = 100.0  # a roll torque of 100 N·m at one sample of trial 2
    applied = total.copy()
    applied[1, 0, 3] = 0.5  # what the clipped rotors gave
    notes = law_notes(history([1.0, 0.9], u_total=total, u_applied=applied))
    assert len(notes) == 1 and notes[0].startswith("saturates: in trial 2 the rotors clip 1 of 10")
    speed = np.abs(rotor_speeds(total[1], p)).max()
    assert f"±{speed:,.0f} rad/s" in notes[0] and "±100 N·m" in notes[0]
    assert CONSTRAINTS_TUTORIAL in notes[0]
    assert law_notes(history([1.0, 0.9], u_total=total, u_applied=total)) == []


def test_one_style_per_law_and_variants_keep_the_colour():
    colors = [s["color"] for s in LAW_STYLES.values()]
    assert len(set(colors)) == len(colors)
    labels = [s["label"] for s in LAW_STYLES.values()]
    assert len(set(labels)) == len(labels)
    base = law_style("gradient")
    for suffix in ("_q", "_guard", "_q_guard", "_relinearized"):
        variant = law_style("gradient" + suffix)
        assert variant["color"] == base["color"] and variant["marker"] == base["marker"]
        assert variant["ls"] != base["ls"] and variant["label"] != base["label"]


def test_a_law_without_an_entry_gets_a_generated_style_the_same_in_every_process():
    """A new law needs no entry in the style table: its style is generated from its name."""
    names = [f"law_{i}" for i in range(12)]
    script = (
        "import json, sys; from ilc_opt.loop.plots import law_style; "
        "print(json.dumps([law_style(n) for n in sys.argv[1:]]))"
    )
    env = {**os.environ, "PYTHONHASHSEED": "12345"}  # another str hash than this process's
    run = subprocess.run(
        [sys.executable, "-c", script, *names], env=env, capture_output=True, text=True, check=True
    )
    generated = [law_style(name) for name in names]
    assert json.loads(run.stdout) == generated
    table = {style["color"] for style in LAW_STYLES.values()}
    assert not table & {style["color"] for style in generated}  # never a tabled law's colour
    assert len({style["color"] for style in generated}) > 1  # not one style for all
    assert [style["label"] for style in generated] == names
