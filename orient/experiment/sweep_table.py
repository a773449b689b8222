"""A sweep's results: one row per run (JSONL, and Parquet when pyarrow is installed), a summary per
swept value and controller, and the plots a lab looks at (success and deformation against each axis).

Rows hold the run's labels (point, oocyte, trial, controller, seed), the design's parameters of its
scenario and every swept value, and its measurements as the experiment's statistics define them
(orient/experiment/stats.py: true final error and maximum deformation, total deformation until the
error first reached zero; None where the run gives none, e.g. faulted). A random sweep's values are
summarised in `bins` equal-count bins of each axis.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .stats import metric_values

MEASURES = ("final_error_deg", "max_deformation_um", "total_deformation_um", "time_to_zero_error_s",
            "time_per_oocyte_s", "cycles")


def rows_of(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One flat row per run."""
    rows = []
    for r in records:
        row: dict[str, Any] = {k: r.get(k) for k in ("point", "oocyte", "trial", "controller", "seed")}
        row.update(r.get("values") or {})
        row["success"] = bool(r.get("reached")) and r.get("fault") is None
        row["fault"] = r.get("fault")
        row.update({k: v for k, v in metric_values(r).items() if k in MEASURES})
        row["wall_time_s"] = r.get("wall_time_s")
        rows.append(row)
    return rows


def write_table(rows: Sequence[dict[str, Any]], out: Path) -> list[Path]:
    """sweep.jsonl, and sweep.parquet when pyarrow is there; the paths written."""
    written = [out / "sweep.jsonl"]
    written[0].write_text("".join(json.dumps(row, default=str) + "\n" for row in rows))
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return written
    pq.write_table(pa.Table.from_pylist(list(rows)), out / "sweep.parquet")
    return [*written, out / "sweep.parquet"]


def groups(rows: Sequence[dict[str, Any]], axis: str, grid: bool, bins: int = 6) -> list[tuple[float, list[int]]]:
    """(value, row indices) along an axis: each grid value, or equal-count bins (at their median) of random draws."""
    values = np.array([float(r[axis]) for r in rows])
    if grid:
        return [(float(v), [i for i, x in enumerate(values) if x == v]) for v in sorted(set(values))]
    order = np.argsort(values, kind="stable")
    return [(float(np.median(values[part])), sorted(int(i) for i in part))
            for part in np.array_split(order, min(bins, len(order))) if len(part)]


def summarise(rows: Sequence[dict[str, Any]], axes: Sequence[str], controllers: Sequence[str],
              grid: bool) -> dict[str, list[dict[str, Any]]]:
    """Per axis: per value (or bin) and controller, n, success rate and mean true maximum deformation."""
    out: dict[str, list[dict[str, Any]]] = {}
    for axis in axes:
        entries = []
        for value, members in groups(rows, axis, grid):
            for c in controllers:
                runs = [rows[i] for i in members if rows[i]["controller"] == c]
                deform = [r["max_deformation_um"] for r in runs if r["max_deformation_um"] is not None]
                entries.append({"value": value, "controller": c, "n": len(runs),
                                "success_rate": sum(r["success"] for r in runs) / len(runs) if runs else None,
                                "max_deformation_um": float(np.mean(deform)) if deform else None})
        out[axis] = entries
    return out


def format_summary(summary: dict[str, list[dict[str, Any]]]) -> str:
    """A text table per axis: value, controller, n, success, mean max deformation."""
    lines = []
    for axis, entries in summary.items():
        lines += [f"{axis}:", f"  {'value':>12}  {'controller':<10} {'n':>4}  {'success':>8}  {'max deformation µm':>18}"]
        for e in entries:
            rate = "–" if e["success_rate"] is None else f"{100 * e['success_rate']:.0f} %"
            deform = "–" if e["max_deformation_um"] is None else f"{e['max_deformation_um']:.2f}"
            lines.append(f"  {e['value']:>12.4g}  {e['controller']:<10} {e['n']:>4}  {rate:>8}  {deform:>18}")
    return "\n".join(lines)


def write_plots(rows: Sequence[dict[str, Any]], summary: dict[str, list[dict[str, Any]]], out: Path,
                controllers: Sequence[str]) -> list[Path]:
    """sweep-AXIS.png per axis: success rate, and true maximum deformation of every run, against the axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for axis, entries in summary.items():
        fig, (ax_s, ax_d) = plt.subplots(1, 2, figsize=(10.0, 3.8))
        for k, c in enumerate(controllers):
            mine = [e for e in entries if e["controller"] == c and e["n"]]
            color = f"C{k}"
            ax_s.plot([e["value"] for e in mine], [100 * e["success_rate"] for e in mine], "o-", color=color, label=c)
            runs = [r for r in rows if r["controller"] == c and r["max_deformation_um"] is not None]
            ax_d.scatter([r[axis] for r in runs], [r["max_deformation_um"] for r in runs], s=10, alpha=0.4,
                         color=color)
            means = [e for e in mine if e["max_deformation_um"] is not None]
            ax_d.plot([e["value"] for e in means], [e["max_deformation_um"] for e in means], "-", color=color, label=c)
        ax_s.set(xlabel=axis, ylabel="success (reached, no fault), %", ylim=(-5, 105))
        ax_d.set(xlabel=axis, ylabel="max deformation, true (µm)")
        for ax in (ax_s, ax_d):
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle(f"sweep over {axis} (n = {len(rows)} runs)")
        fig.tight_layout()
        path = out / f"sweep-{axis.replace('.', '_')}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written
