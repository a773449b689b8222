"""The experiment's figures, as PNG files: deformation per oocyte (the paper's Fig. 9(a))
and total deformation per controller (Fig. 8(f))."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from .stats import metric_values


def write_plots(records: Sequence[dict[str, Any]], result: dict[str, Any], out_dir: str | Path,
                controllers: Sequence[str]) -> list[Path]:
    """Write the figures into `out_dir` (created); the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    oocytes = sorted({r["oocyte"] for r in records})

    # Fig. 9(a): maximum deformation of each oocyte over its trials, one box per oocyte and controller
    fig, ax = plt.subplots(figsize=(max(6.0, 0.6 * len(oocytes) * len(controllers)), 4.0))
    width = 0.8 / max(1, len(controllers))
    for k, name in enumerate(controllers):
        data = [[v for r in records if r["controller"] == name and r["oocyte"] == i
                 if (v := metric_values(r)["max_deformation_um"]) is not None] for i in oocytes]
        positions = [i + 1 + (k - (len(controllers) - 1) / 2) * width for i in range(len(oocytes))]
        box = ax.boxplot([d if d else [float("nan")] for d in data], positions=positions, widths=width * 0.9,
                         patch_artist=True, manage_ticks=False)
        for patch in box["boxes"]:
            patch.set_facecolor(f"C{k}")
            patch.set_alpha(0.6)
        ax.plot([], [], "s", color=f"C{k}", label=name)
    ax.axhline(4.0, color="grey", ls="--", lw=0.8, label="paper: every oocyte < 4 µm")
    ax.set_xticks(range(1, len(oocytes) + 1), [str(i + 1) for i in oocytes])
    ax.set_xlabel("oocyte")
    ax.set_ylabel("maximum deformation, true (µm)")
    ax.set_ylim(bottom=0.0)
    ax.set_title("Deformation per oocyte (cf. paper Fig. 9(a))")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "fig9a_deformation_per_oocyte.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    written.append(path)

    # Fig. 8(f): total deformation until the error first reaches zero, per controller
    fig, ax = plt.subplots(figsize=(4.5, 4.0))
    data = [[v for r in records if r["controller"] == name
             if (v := metric_values(r)["total_deformation_um"]) is not None] for name in controllers]
    ax.boxplot([d if d else [float("nan")] for d in data], patch_artist=True)
    ax.set_xticks(range(1, len(controllers) + 1), [f"{c}\n(n = {len(d)})" for c, d in zip(controllers, data)])
    ax.set_ylabel("total deformation until error 0 (µm)")
    ax.set_ylim(bottom=0.0)
    p = result.get("lqr_vs_pid_p")
    ax.set_title("Total deformation (cf. Fig. 8(f))" + (f"\nLQR vs PID Welch p = {p:.2g}" if p is not None else ""))
    fig.tight_layout()
    path = out / "fig8f_total_deformation.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    written.append(path)
    return written
