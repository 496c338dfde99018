"""The benchmark's report: one row per measurement, the targets that apply to it, the limits.

Only what was measured is printed: a case that did not run (budget, size)
has no row, and a target appears only beside a measurement it judges. The
"limit" column is a flop count divided by the GEMM rate measured in the same
run (an estimate, labelled so): the time a compiled implementation doing
only the essential arithmetic at the machine's best rate would need.
"""

from __future__ import annotations

import math

__all__ = ["TARGETS", "flop_estimates", "report", "targets"]

#: ``(law, N, quantity, sense, threshold, unit)``; quantities: ``first`` (build and
#: first update, s), ``trial`` (median per-trial update, s), ``ratio_first``
#: (dense baseline / ours, build and first update), ``memory`` (the law's peak, MB:
#: the larger of tracemalloc's and the RSS rise), ``growth`` (exponent of the
#: per-trial time between the two sizes given as ``N``).
TARGETS = (
    ("gradient", 2000, "first", "≤", 0.020, "s"),
    ("gradient", 100_000, "first", "≤", 0.4, "s"),
    ("optimal_gain", 2000, "first", "≤", 0.020, "s"),
    ("optimal_gain", 100_000, "first", "≤", 0.4, "s"),
    ("norm_optimal", 2000, "ratio_first", "≥", 100.0, "× dense"),
    ("norm_optimal", 100_000, "first", "≤", 2.5, "s"),
    ("norm_optimal", 100_000, "trial", "≤", 0.1, "s"),
    ("norm_optimal", 100_000, "memory", "≤", 512.0, "MB"),
    ("constrained_norm_optimal", 10_000, "trial", "≤", 1.0, "s"),
    ("constrained_norm_optimal", 50_000, "trial", "≤", 5.0, "s"),
    ("constrained_norm_optimal", (10_000, 50_000), "growth", "≤", 1.1, "(exponent of N)"),
    ("LinearModel.simulate", 100_000, "first", "≤", 0.3, "s"),
    ("LinearModel.simulate", 100_000, "memory", "≤", 100.0, "MB"),
)


def _entry(doc: dict, law: str, N) -> dict:
    if law == "LinearModel.simulate":
        return {"ours": doc["simulation"].get(str(N), {}).get("linear", {})}
    return doc["laws"].get(law, {}).get(str(N), {})


def _quantity(doc: dict, law: str, N, quantity: str):
    if quantity == "growth":
        a, b = (_entry(doc, law, n).get("ours", {}).get("trial_s") for n in N)
        return None if not a or not b else math.log(b / a) / math.log(N[1] / N[0])
    entry = _entry(doc, law, N)
    ours = entry.get("ours", {})
    if quantity == "first" and "first_s" in ours:
        return ours.get("build_s", 0.0) + ours["first_s"]
    if quantity == "trial":
        return ours.get("trial_s")
    if quantity == "ratio_first":
        return entry.get("dense", {}).get("ratio_first")
    if quantity == "memory":
        seen = [ours.get("law_peak_mb"), ours.get("peak_rss_delta_mb")]
        seen = [v for v in seen if v is not None]
        return max(seen) if seen else None
    return None


def targets(doc: dict) -> list[dict]:
    """The targets whose measurement exists in ``doc``, each with its verdict."""
    out = []
    for law, N, quantity, sense, threshold, unit in TARGETS:
        value = _quantity(doc, law, N, quantity)
        if value is None:
            continue
        met = value <= threshold if sense == "≤" else value >= threshold
        sizes = "/".join(map(str, N)) if isinstance(N, tuple) else str(N)
        out.append(
            {
                "law": law,
                "N": sizes,
                "quantity": quantity,
                "target": f"{sense} {threshold:g} {unit}",
                "measured": value,
                "met": bool(met),
            }
        )
    return out


def flop_estimates(law: str, model, mu, N: int, ours: dict, machine: dict) -> dict:
    """The per-trial "limit" of a law at ``N``: essential flops / the measured GEMM rate.

    - gradient, optimal gain: two linear simulations (``Gᵀe`` backwards,
      ``G Gᵀe`` forwards), ``2 N · 2 (n² + n m + p n + p m)`` flops;
    - norm-optimal (Riccati): the feedforward sweep and the forward simulation,
      ``2 N · 2 (n² + 2 n m + p n)``;
    - constrained: the interior-point iterations the law took (measured) times one
      Riccati factorisation of the banded KKT system per iteration,
      ``N ((n+m)³/3 + 2 n² (n+m) + 2 k (n+m)²)`` with ``k`` inequality rows per
      sample (two per rotor).
    """
    rate = machine.get("gemm_flops_per_s")
    if not rate:
        return {}
    n, m, p = model.n_states, model.n_inputs, model.n_outputs
    if law in ("gradient", "optimal_gain"):
        flops = 2 * N * 2 * (n * n + n * m + p * n + p * m)
        what = "two linear simulations"
    elif law == "norm_optimal":
        flops = 2 * N * 2 * (n * n + 2 * n * m + p * n)
        what = "Riccati feedforward sweep and one simulation"
    else:
        its = ours.get("qp_iterations") or []
        if not its:
            return {}
        s, k = n + m, 2 * 4
        per = N * (s**3 / 3 + 2 * n * n * s + 2 * k * s * s)
        flops = float(sorted(its)[len(its) // 2]) * per
        what = f"{sorted(its)[len(its) // 2]} interior-point iterations × one Riccati factorisation"
    return {"trial_s": flops / rate, "flops": flops, "what": what, "estimated": True}


def _t(v) -> str:
    if v is None:
        return "—"
    if v < 1e-3:
        return f"{v * 1e6:.3g} µs"
    return f"{v * 1e3:.3g} ms" if v < 1 else f"{v:.3g} s"


def _mb(v) -> str:
    return "—" if v is None else f"{v:.0f}"


HEAD = (
    f"{'law':<26}{'impl':<10}{'N':>7} │{'build+1st':>10}{'per trial':>10}"
    f"{'limit*':>10}{'×limit':>7} │{'law MB':>7}{'RSS MB':>7} │{'vs ours':>8}{'rel diff':>9}"
)


def _row(law: str, impl: str, N: str, case: dict, estimate: dict) -> str:
    first = case.get("build_s", 0.0) + case["first_s"]
    trial = case.get("trial_s")
    limit = estimate.get("trial_s") if impl == "ours" else None
    times = f"{trial / limit:.3g}" if trial and limit else "—"
    vs = case.get("ratio_trial")
    diff = case.get("max_rel_diff")
    return (
        f"{law:<26}{impl:<10}{N:>7} │{_t(first):>10}{_t(trial):>10}{_t(limit):>10}{times:>7} │"
        f"{_mb(case.get('law_peak_mb')):>7}{_mb(case.get('peak_rss_delta_mb')):>7} │"
        f"{'—' if vs is None else f'{vs:.3g}×':>8}{'—' if diff is None else f'{diff:.1e}':>9}"
    )


def report(doc: dict) -> str:
    """The measured rows, each followed by the targets that judge it, then what did not run."""
    lines = [HEAD, "─" * len(HEAD)]
    verdicts = {}
    for t in doc.get("targets", []):
        verdicts.setdefault((t["law"], t["N"].split("/")[-1]), []).append(t)

    def judged(law, N):
        for t in verdicts.get((law, N), []):
            word = "met" if t["met"] else "MISSED"
            extra = f" (N={t['N']})" if "/" in t["N"] else ""
            what = {"ratio_first": "build+1st vs dense"}.get(t["quantity"], t["quantity"])
            lines.append(f"{'':<8}target {what}{extra} {t['target']}: {t['measured']:.3g}, {word}")

    for law, sizes in doc["laws"].items():
        for N, entry in sizes.items():
            for impl, case in entry.items():
                if isinstance(case, dict) and "first_s" in case:
                    lines.append(_row(law, impl, N, case, entry.get("estimate", {})))
            judged(law, N)
    for N, entry in doc["simulation"].items():
        for impl, name in (
            ("ours", "nonlinear trial"),
            ("loop", "nonlinear trial"),
            ("linear", "LinearModel.simulate"),
        ):
            case = entry.get(impl, {})
            if "first_s" in case:
                label = {"ours": "ours", "loop": "py loop", "linear": "ours"}[impl]
                lines.append(_row(name, label, N, case, {}))
        judged("LinearModel.simulate", N)
    if len(lines) == 2:
        lines.append("(nothing measured: see below)")
    rate = doc["machine"].get("gemm_flops_per_s")
    lines += [
        "",
        "build+1st: the law's constructor and first update (imports excluded); per trial: the",
        f"median of {doc['repeats']} later updates; medians over {doc['processes']} fresh "
        "process(es); BLAS threads pinned.",
        "* limit: an ESTIMATE, the essential flops of a trial (see flop_estimates) at the GEMM",
        "  rate" + (f" measured here ({rate / 1e9:.3g} Gflop/s)." if rate else " (not measured)."),
        "law MB: tracemalloc's peak in the law's own calls; RSS MB: the process's peak RSS rise "
        "(sees C++ allocations).",
        "vs ours: the baseline's per-trial time / ours (> 1: ours is faster).",
    ]
    if doc.get("stopped"):
        lines += ["", "not measured (budget):", *(f"  {s}" for s in doc["stopped"])]
    lines.append(f"total run time: {doc['total_time_s']:.0f} s of a {doc['budget_s']:.0f} s budget")
    return "\n".join(lines)
