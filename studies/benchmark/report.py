"""The benchmark's report: its targets, met or not, and the table of ratios."""

from __future__ import annotations

__all__ = ["HEAD", "report", "row", "sim_row", "targets"]


def _get(doc, law, N, *path):
    node = doc["laws"].get(law, {}).get(str(N), {})
    for p in path:
        node = node.get(p) if isinstance(node, dict) else None
    return node


def targets(doc: dict) -> list[dict]:
    out = []

    def add(what, target, value, ok, note=""):
        met = None if value is None else bool(ok(value))
        out.append({"what": what, "target": target, "measured": value, "met": met, "note": note})

    for law in ("gradient", "optimal_gain", "norm_optimal"):
        add(
            f"{law} per trial, N=2000",
            "≥ 5× dense",
            _get(doc, law, 2000, "ratio_trial"),
            lambda r: r >= 5,
        )
        add(
            f"{law} first update, N=2000",
            "≥ 100× dense",
            _get(doc, law, 2000, "ratio_first"),
            lambda r: r >= 100,
        )
    law = "constrained_norm_optimal"
    for kind in ("first", "trial"):
        ratio = _get(doc, law, 2000, f"ratio_{kind}")
        note = ""
        est = _get(doc, law, 2000, f"dense_estimated_{kind}_s")
        if ratio is None and est:
            ours = _get(doc, law, 2000, "ours", f"{kind}_s")
            ratio = est / ours if ours else None
            power = 3 if kind == "first" else 2
            note = (
                f"ESTIMATED: dense not run, {est:.0f} s scaled by N^{power} from the "
                "largest size run"
            )
        add(f"{law} {kind}, N=2000", "≥ 50× dense", ratio, lambda r: r >= 50, note)
    for law in ("gradient", "optimal_gain", "norm_optimal"):
        add(
            f"{law} per trial, N=100000",
            "≤ 0.2 s",
            _get(doc, law, 100_000, "ours", "trial_s"),
            lambda t: t <= 0.2,
        )
        add(
            f"{law} peak memory, N=100000",
            "≤ 1 GB (process peak RSS)",
            _get(doc, law, 100_000, "ours", "peak_rss_mb"),
            lambda mb: mb <= 1024,
        )
    sim = doc["simulation"].get("400", {})
    add(
        "nonlinear trial, N=400",
        "≥ 10× per-step Python loop",
        sim.get("ratio_trial"),
        lambda r: r >= 10,
    )
    return out


def _t(v) -> str:
    if v is None:
        return "—"
    return f"{v * 1e3:.3g} ms" if v < 1 else f"{v:.3g} s"


def _x(v) -> str:
    return "—" if v is None else f"{v:.3g}×"


def _mb(case: dict) -> str:
    v = case.get("peak_rss_delta_mb")
    return "—" if v is None else f"{v:.0f}"


HEAD = (
    f"{'law':<25}{'N':>7} │{'ours/trial':>11}{'dense/trial':>12}{'ratio':>8} │{'ours/1st':>10}"
    f"{'dense/1st':>11}{'ratio':>8} │{'MB ours':>8}{'dense':>7} │{'rel diff':>9}"
)


def row(law: str, N: int, e: dict) -> str:
    o, d = e["ours"], e["dense"]
    diff = e.get("max_rel_diff")
    return (
        f"{law:<25}{N:>7} │{_t(o.get('trial_s')):>11}{_t(d.get('trial_s')):>12}"
        f"{_x(e.get('ratio_trial')):>8} │{_t(o.get('first_s')):>10}{_t(d.get('first_s')):>11}"
        f"{_x(e.get('ratio_first')):>8} │{_mb(o):>8}{_mb(d):>7} │"
        f"{'—' if diff is None else f'{diff:.1e}':>9}"
    )


def sim_row(N: int, e: dict) -> str:
    o, p = e["ours"], e["python_loop"]
    diff = e.get("max_rel_diff")
    return (
        f"{'nonlinear trial (sim)':<25}{N:>7} │{_t(o.get('trial_s')):>11}"
        f"{_t(p.get('trial_s')):>12}{_x(e.get('ratio_trial')):>8} │{_t(o.get('first_s')):>10}"
        f"{_t(p.get('first_s')):>11}{_x(e.get('ratio_first')):>8} │{_mb(o):>8}{_mb(p):>7} │"
        f"{'—' if diff is None else f'{diff:.1e}':>9}"
    )


def report(doc: dict) -> str:
    """The table (ratios are dense / ours: > 1 means ours is faster), notes and targets."""
    lines = [HEAD, "─" * len(HEAD)]
    notes = []
    for law, sizes in doc["laws"].items():
        for N, e in sizes.items():
            lines.append(row(law, int(N), e))
            for who in ("ours", "dense"):
                why = e[who].get("skipped") or e[who].get("first_skipped")
                if why:
                    notes.append(f"  {law}, N={N}, {who}: {why}")
    for N, e in doc["simulation"].items():
        lines.append(sim_row(int(N), e))
        for who in ("ours", "python_loop"):
            if e[who].get("skipped"):
                notes.append(f"  simulation, N={N}, {who}: {e[who]['skipped']}")
    lines += [
        "",
        "sim row: 'dense' = the per-step Python RK4 loop; MB = peak RSS above start",
        *(["notes:", *notes] if notes else []),
        "",
        "targets:",
    ]
    for t in doc["targets"]:
        verdict = {True: "met", False: "MISSED", None: "not measured"}[t["met"]]
        if t["note"].startswith("ESTIMATED") and t["met"] is not None:
            verdict += " (estimated)"
        val = t["measured"]
        shown = "—" if val is None else f"{val:.3g}"
        note = f"  ({t['note']})" if t["note"] else ""
        lines.append(f"  {t['what']:<44} {t['target']:<28} {shown:>9}  {verdict}{note}")
    lines.append(f"total run time: {doc['total_time_s']:.0f} s")
    return "\n".join(lines)
