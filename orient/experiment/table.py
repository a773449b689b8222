"""The experiment's table: ours (mean ± sd, n) per controller, the paper's figures beside them.

Plain text in Markdown pipe form, so the terminal output pastes as it is into a README.
"""

from __future__ import annotations

from typing import Any, Sequence

# metric -> (label, format of mean/sd)
ROWS: tuple[tuple[str, str, str], ...] = (
    ("final_error_deg", "final orientation error, true (°)", "{:.2f}"),
    ("max_deformation_um", "maximum deformation, true (µm)", "{:.2f}"),
    ("total_deformation_um", "total deformation until error 0 (µm)", "{:.2f}"),
    ("total_deformation_commanded_um", "  same, commanded d' (µm)", "{:.2f}"),
    ("time_to_zero_error_s", "time until error 0 (s)", "{:.2f}"),
    ("time_per_oocyte_s", "time per oocyte, bench (s)", "{:.1f}"),
    ("cycles", "cycles", "{:.1f}"),
    ("max_deformation_from_contact_um", "  max. deformation from the first in-plane push, true (µm)", "{:.2f}"),
    ("young_modulus_error_pct", "stiffness estimate's error, |E − E_true|/E_true (%)", "{:.1f}"),
    ("mu_injection_error", "μI estimate − truth (static)", "{:+.3f}"),
    ("mu_holding_error", "μH estimate − truth (static)", "{:+.3f}"),
)

# metrics whose median gets a row of its own under them (a few long runs carry their means)
MEDIAN_ROWS = {"total_deformation_um": "  same, median (µm)"}

# The paper's figures (design/method.md, results table), per metric and controller.
PAPER: dict[str, dict[str, str]] = {
    "final_error_deg": {"lqr": "0.7 ± 0.3 (n = 150)"},
    "max_deformation_um": {"lqr": "2.70 ± 0.37 (n = 150), all < 4"},
    "total_deformation_um": {"lqr": "20.61 ± 5.16 (n = 50)", "pid": "35.19 ± 10.53 (n = 50)"},
    "time_to_zero_error_s": {"lqr": "1.2 (Fig. 8 example)", "pid": "1.8 (Fig. 8 example)", "none": "never"},
    "time_per_oocyte_s": {"lqr": "10–15"},
    "success_rate": {"lqr": "150 of 150"},
    "lqr_vs_pid_p": {"lqr": "P < 0.01"},
}


def _stat(m: dict[str, Any] | None, fmt: str) -> str:
    if not m or not m.get("n"):
        return "– (n = 0)"
    mean = fmt.format(m["mean"])
    sd = "–" if m.get("sd") is None else fmt.format(m["sd"])
    return f"{mean} ± {sd} (n = {m['n']})"


def _median(m: dict[str, Any] | None, fmt: str) -> str:
    if not m or m.get("median") is None:          # None exactly when no value is present (stats.describe)
        return "–"
    return f"{fmt.format(m['median'])} (n = {m['n']})"


def _p(p: float | None) -> str:
    if p is None:
        return "–"
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"


def _by_state(seconds: dict[str, float] | None) -> str:
    """The mean bench seconds per state as `orient run` says them (summary.time_by_state_text), or a dash."""
    from orient.orchestrator.summary import time_by_state_text

    return time_by_state_text(seconds) or "–"


def format_table(result: dict[str, Any], controllers: Sequence[str] | None = None) -> str:
    """Rows: metrics; columns: per controller ours, then the paper's where it gives one."""
    ctrl = result["controllers"]
    names = list(controllers or ctrl)
    paper_cols = [c for c in names if any(c in PAPER[k] for k in PAPER)]
    header = ["metric", *[f"{c} (ours)" for c in names], *[f"{c} (paper)" for c in paper_cols]]
    rows: list[list[str]] = []
    for key, label, fmt in ROWS:
        rows.append([label, *[_stat(ctrl[c].get(key), fmt) for c in names],
                     *[PAPER.get(key, {}).get(c, "") for c in paper_cols]])
        if key in MEDIAN_ROWS:
            rows.append([MEDIAN_ROWS[key], *[_median(ctrl[c].get(key), fmt) for c in names], *["" for _ in paper_cols]])
        if key == "time_per_oocyte_s":
            rows.append(["  of which, by state (mean s)",
                         *[_by_state(ctrl[c].get("bench_time_by_state_s")) for c in names], *["" for _ in paper_cols]])
    rows.append(["success rate (reached, no fault)",
                 *[f"{ctrl[c]['reached']} of {ctrl[c]['runs']} ({100 * (ctrl[c]['success_rate'] or 0):.0f} %)"
                   for c in names],
                 *[PAPER["success_rate"].get(c, "") for c in paper_cols]])
    rows.append(["stiffness estimate within 15 %",
                 *[f"{w['within']} of {w['n']}" if (w := ctrl[c].get("stiffness_within")) and w["n"] else "–"
                   for c in names], *["" for _ in paper_cols]])
    rows.append(["faulted runs (count as failures)", *[str(ctrl[c]["faults"]) for c in names], *["" for _ in paper_cols]])
    rows.append(["wall time per run (s)", *[_stat(ctrl[c].get("wall_time_s"), "{:.1f}") for c in names],
                 *["" for _ in paper_cols]])
    if result.get("lqr_vs_pid") is not None:
        w, pr = result["lqr_vs_pid"], result.get("lqr_vs_pid_paired") or {}
        text = (f"Welch p = {_p(w['p'])} (n = {w['n_a']}, {w['n_b']}); "
                f"paired p = {_p(pr.get('p'))} (n = {pr.get('n', 0)})")
        rows.append(["total deformation, LQR vs PID", text, *["" for _ in names[1:]],
                     *[PAPER["lqr_vs_pid_p"].get(c, "") for c in paper_cols]])
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"

    out = [line(header), "| " + " | ".join("-" * w for w in widths) + " |", *[line(r) for r in rows]]
    return "\n".join(out)


def fault_lines(result: dict[str, Any]) -> list[str]:
    """One line per controller with faults: how many and the commonest reasons."""
    lines = []
    for name, c in result["controllers"].items():
        if c["faults"]:
            reasons = "; ".join(f"{n}× {r}" for r, n in c["fault_reasons"].items())
            lines.append(f"{name}: {c['faults']} of {c['runs']} runs faulted ({reasons})")
        if c.get("not_reached_reasons"):
            reasons = "; ".join(f"{n}× {r}" for r, n in c["not_reached_reasons"].items())
            lines.append(f"{name}: not reached without a fault: {reasons}")
    return lines
