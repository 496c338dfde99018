"""The feasibility LP behind InfeasibleError never takes the process down (issue 21, point 5).

HiGHS (``scipy.optimize.linprog``) crashed the Python process (exit 139) on
some infeasible constrained problems and returned status 4 with no answer on
another, which was then reported as "the constraints can hold". Both are
injected here into ``linprog`` itself (by a ``sitecustomize`` module that
patches it in every interpreter the test starts, and by ``monkeypatch`` in
this one), wherever :func:`~ilc_opt.qp.infeasibility` runs it.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.optimize
import scipy.sparse as sp

from ilc_opt import InfeasibleError, SolverError
from ilc_opt.qp.solve import infeasibility, solve_qp

ROOT = Path(__file__).resolve().parents[2]

#: ``linprog`` replaced, in each interpreter that imports it, as $ILC_TEST_LINPROG says.
SITECUSTOMIZE = """
import os
how = os.environ.get("ILC_TEST_LINPROG")
if how:
    import scipy.optimize
    from scipy.optimize import OptimizeResult

    def linprog(c, *args, **kwargs):
        if how == "segfault":
            import signal
            os.kill(os.getpid(), signal.SIGSEGV)
        x = [float("nan")] * len(c)
        return OptimizeResult(x=x, status=4, success=False, message="numerical difficulties")

    scipy.optimize.linprog = linprog
"""


def infeasible_box():
    """``x ≤ −1`` and ``x ≥ 1`` as rows of ``G``: no point meets both."""
    G = sp.csr_matrix(np.array([[1.0], [-1.0]]))
    return G, np.array([-1.0, -1.0])


@pytest.fixture
def patched(tmp_path, monkeypatch):
    """Set how ``linprog`` misbehaves, here and in every interpreter started from here."""
    (tmp_path / "sitecustomize.py").write_text(SITECUSTOMIZE)
    path = os.pathsep.join([str(tmp_path), str(ROOT), os.environ.get("PYTHONPATH", "")])
    monkeypatch.setenv("PYTHONPATH", path)

    def patch(how: str) -> None:
        monkeypatch.setenv("ILC_TEST_LINPROG", how)
        if how != "segfault":  # this process must survive to report
            # kept for monkeypatch to restore, then replaced by the same patch
            monkeypatch.setattr(scipy.optimize, "linprog", scipy.optimize.linprog)
            exec(SITECUSTOMIZE, {})

    return patch


def test_the_check_itself_is_right_unpatched():
    """Independent truths: ``x − 2s ≤ −1`` and ``−x − 2s ≤ −1`` (the box with ``s (1 + |h|)``)
    add up to ``s ≥ 1/2``, met at ``x = 0``; ``x ≤ 1, −x ≤ 1`` holds at ``s = 0``."""
    G, h = infeasible_box()
    assert infeasibility(G, h, None, None, None, None, 1) == pytest.approx(0.5, rel=1e-9)
    assert infeasibility(G, np.array([1.0, 1.0]), None, None, None, None, 1) == 0.0


def test_a_non_optimal_status_is_unknown_never_feasible(patched):
    patched("status4")
    G, h = infeasible_box()
    assert math.isnan(infeasibility(G, h, None, None, None, None, 1))
    with pytest.raises(SolverError) as info:
        solve_qp(sp.eye(1, format="csc"), np.zeros(1), G=G, h=h, solver="osqp")
    message = str(info.value)
    assert not isinstance(info.value, InfeasibleError)
    assert "although the constraints can hold" not in message
    assert "unknown" in message and "osqp" in message, message


def test_a_crashing_lp_does_not_take_the_process_down(patched, tmp_path):
    """The measured fault: exit 139 from inside linprog; now the caller gets 'unknown'."""
    patched("segfault")
    driver = textwrap.dedent(
        """
        import numpy as np, scipy.sparse as sp
        from ilc_opt import SolverError
        from ilc_opt.qp.solve import solve_qp
        G = sp.csr_matrix(np.array([[1.0], [-1.0]]))
        try:
            solve_qp(sp.eye(1, format="csc"), np.zeros(1), G=G, h=np.array([-1.0, -1.0]),
                     solver="osqp")
        except SolverError as exc:
            print(type(exc).__name__, exc)
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", driver], capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    assert done.returncode == 0, (done.returncode, done.stderr)
    assert done.stdout.startswith("SolverError osqp: no solution"), done.stdout
    assert "unknown" in done.stdout and "can hold" not in done.stdout.replace("can all hold", "")


@pytest.mark.parametrize("seed", range(3))
def test_the_isolated_lp_answers_as_linprog_here(seed):
    """Rows, equalities and a box of a random problem: the same ``s`` as HiGHS in this process."""
    rng = np.random.default_rng(seed)
    n, k, m = 6, 9, 2
    G, A = sp.csr_matrix(rng.standard_normal((k, n))), sp.csr_matrix(rng.standard_normal((m, n)))
    h, b = rng.standard_normal(k) - 2.0 * seed, rng.standard_normal(m)
    lb, ub = -np.ones(n), np.ones(n)
    c = np.append(np.zeros(n), 1.0)
    expected = scipy.optimize.linprog(
        c,
        A_ub=sp.hstack([G, sp.csr_matrix(-(1 + np.abs(h))[:, None])]),
        b_ub=h,
        A_eq=sp.hstack([A, sp.csr_matrix((m, 1))]),
        b_eq=b,
        bounds=[*zip(lb, ub, strict=True), (0, None)],
        method="highs",
    )
    assert expected.status == 0
    assert infeasibility(G, h, A, b, lb, ub, n) == expected.x[-1]
