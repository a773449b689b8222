"""Calibration of the detector's frame score: temperature fitted on one evaluation block, judged on another.

    .venv/bin/python benchmarks/bench_vision_calibration.py [--model FILE] [--frames 150]
        [--write-into FILE] [--figure docs/reliability.png]

For each render style (schematic, bench), Table-I frames of evaluation block --fit-seed (default 8)
give (p, candidate is the in-focus polar body) pairs; the temperature T is fitted on both styles
pooled (orient/vision/calibration.py). On block --test-seed (default 9) the reliability bins and
the expected calibration error (ECE) are printed before and after, per style. --write-into stores
T in that weights file's meta (`calibration`), --figure draws the reliability diagram.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys

import numpy as np

STYLES = ("schematic", "bench")


def scores(pipe, block: int, frames: int, style: str) -> tuple[np.ndarray, np.ndarray]:
    """(p, label) of the Table-I frames of an evaluation block in a style."""
    from orient.vision.dataset import evaluation_seeds, render
    from orient.vision.evaluate import evaluate

    res = evaluate(pipe, evaluation_seeds(block, frames).start, frames,
                   renderer=functools.partial(render, style=style))
    recs = res.table_records
    return (np.array([r.p for r in recs]), np.array([r.kind == "in_focus" and r.near for r in recs], float))


def _table(bins, ece: float) -> str:
    rows = [f"    {b.lo:.1f}-{b.hi:.1f}: n {b.n:4d}  mean p {b.mean_p:.3f}  observed {b.observed:.3f}" for b in bins]
    return "\n".join(rows + [f"    ECE {ece:.4f}"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None)
    ap.add_argument("--frames", type=int, default=150, help="Table-I frames per style and block")
    ap.add_argument("--fit-seed", type=int, default=8)
    ap.add_argument("--test-seed", type=int, default=9)
    ap.add_argument("--write-into", default=None)
    ap.add_argument("--figure", default=None)
    args = ap.parse_args(argv)

    from orient.vision.calibration import calibrated, fit_temperature, nll, reliability
    from orient.vision.pipeline import VisionPipeline

    pipe = VisionPipeline(args.model)
    fit = {s: scores(pipe, args.fit_seed, args.frames, s) for s in STYLES}
    p_fit = np.concatenate([fit[s][0] for s in STYLES])
    y_fit = np.concatenate([fit[s][1] for s in STYLES])
    t = fit_temperature(p_fit, y_fit)
    print(f"temperature {t:.3f} fitted on {len(p_fit)} frames of block {args.fit_seed} "
          f"(NLL {nll(p_fit, y_fit):.4f} -> {nll(calibrated(p_fit, t), y_fit):.4f})")
    out = {"temperature": t, "fit_block": args.fit_seed, "fit_frames": int(len(p_fit)), "test_block": args.test_seed,
           "styles": {}}
    test = {s: scores(pipe, args.test_seed, args.frames, s) for s in STYLES}
    for s in STYLES:
        p, y = test[s]
        raw, ece_raw = reliability(p, y)
        cal, ece_cal = reliability(calibrated(p, t), y)
        print(f"{s}, block {args.test_seed} ({len(p)} frames): raw\n{_table(raw, ece_raw)}\n  calibrated\n"
              f"{_table(cal, ece_cal)}")
        out["styles"][s] = {"frames": int(len(p)), "ece_raw": ece_raw, "ece_calibrated": ece_cal,
                            "nll_raw": nll(p, y), "nll_calibrated": nll(calibrated(p, t), y),
                            "bins_calibrated": [b.__dict__ for b in cal], "bins_raw": [b.__dict__ for b in raw]}
    if args.figure:
        _figure(args.figure, test, t)
    if args.write_into:
        import torch

        blob = torch.load(args.write_into, map_location="cpu", weights_only=False)
        blob.setdefault("meta", {})["calibration"] = {k: v for k, v in out.items() if k != "styles"} | {
            "ece": {s: (out["styles"][s]["ece_raw"], out["styles"][s]["ece_calibrated"]) for s in STYLES}}
        torch.save(blob, args.write_into)
        print(f"wrote the temperature into {args.write_into}", file=sys.stderr)
    print(json.dumps(out, default=float))
    return 0


def _figure(path: str, test: dict, t: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from orient.vision.calibration import calibrated, reliability

    fig, axes = plt.subplots(1, 2, figsize=(8, 4))
    for ax, s in zip(axes, STYLES):
        p, y = test[s]
        for label, q, m in (("raw p", p, "o--"), (f"calibrated (T = {t:.2f})", calibrated(p, t), "s-")):
            bins, ece = reliability(q, y)
            ax.plot([b.mean_p for b in bins], [b.observed for b in bins], m, label=f"{label}, ECE {ece:.3f}")
        ax.plot([0, 1], [0, 1], ":", color="grey")
        ax.set(title=f"{s} style ({len(p)} frames)", xlabel="score", ylabel="fraction that is the polar body",
               xlim=(0, 1), ylim=(0, 1))
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
