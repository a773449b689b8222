"""The paper's Table I for the polar body detector, on fresh emulator frames training never saw.

Frames come from seeds 1_000_000 + seed*10000 on (training uses seeds below 1_000_000),
drawn with the emulator's varied oocytes (size, shape, focus, debris, look-alikes). The
N Table-I frames are, as issue 4 says, those with the polar body in focus (|defocus| <=
4 um) and those where none is visible (the emulator's `polar_body_visible` false: out of
focus beyond visibility, turned away, out of frame); seeds are rendered until N such
frames are scored. Frames with a visible polar body 4-12 um out of focus are in neither
class: they are reported apart (`apart` in --json), counted both as negatives and as
positives (orient/vision/evaluate.py). Counted per frame (orient/vision/metrics.py).
The main model is the CNN with its second stage (orient/vision/verifier.py: p =
min(p_cnn, sqrt(q)) >= 0.33); --no-stage2 measures the CNN alone. The ablation runs the
model trained without data balancing (shipped beside the main one, see
orient/models/MODEL_CARD.md; it has no second stage) with no cytoplasm exclusion. Exit
status 1 if the paper's figures (accuracy >= 97.6 %, ROC AUC >= 0.977) are not met.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from orient.errors import InputError

EXAMPLE = "orient eval-detector --images 300 --seed 0 --json"
PAPER = {"accuracy": 0.976, "roc_auc": 0.977}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--images", type=int, default=300, help="fresh emulator frames (default 300)")
    parser.add_argument("--seed", type=int, default=0, help="which block of evaluation seeds (default 0)")
    parser.add_argument("--model", default=None, help="weights to evaluate (default: the shipped model)")
    parser.add_argument("--ablation-model", default=None,
                        help="weights trained without balancing (default: the shipped ablation model)")
    parser.add_argument("--no-ablation", action="store_true", help="skip the ablation")
    parser.add_argument("--no-stage2", action="store_true",
                        help="the first stage (CNN) alone: ignore the model's second stage")
    parser.add_argument("--threshold", type=float, default=0.33, help="detection threshold (default 0.33, the paper's)")
    parser.add_argument("--style", choices=("schematic", "bench"), default="schematic",
                        help="render style of the frames (default schematic, the closed loop's)")
    parser.add_argument("--json", action="store_true", help="one JSON document on stdout")


def _clean(v):
    """JSON-safe: non-finite floats become null, in nested dicts and lists too."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _row(name: str, t: dict) -> str:
    return (f"{name:<34} acc {t['accuracy']:.3f}  prec {t['precision']:.3f}  sens {t['sensitivity']:.3f}  "
            f"spec {t['specificity']:.3f}  F1 {t['f1']:.3f}  ROC AUC {t['roc_auc']:.3f}  PR AUC {t['pr_auc']:.3f}")


METRICS = ("accuracy", "precision", "sensitivity", "specificity", "f1", "roc_auc", "pr_auc", "counts")


def _apart(res, threshold: float) -> dict:
    """The frames outside Table I (visible polar body 4-12 um out of focus), counted both ways."""
    from orient.vision.metrics import table

    recs = res.apart_records
    kinds = {k: sum(r.kind == k for r in recs) for k in ("gray", "defocused")}
    hits = [r for r in recs if r.p >= threshold]
    as_neg = table(res.outcomes + res.apart_outcomes(False), threshold)
    as_pos = table(res.outcomes + res.apart_outcomes(True), threshold)
    return {
        "n": len(recs), "frame_kinds": kinds,
        "note": "visible polar body 4-12 um out of focus: neither in focus nor out of sight; not in Table I",
        "alone": {"detected": len(hits), "detected_on_it": sum(r.near for r in hits),
                  "detected_elsewhere": sum(not r.near for r in hits), "not_detected": len(recs) - len(hits),
                  "by_kind": {k: {"n": kinds[k], "detected": sum(r.kind == k for r in hits),
                                  "detected_on_it": sum(r.kind == k and r.near for r in hits)} for k in kinds}},
        "as_negatives": {k: as_neg[k] for k in METRICS},
        "as_positives": {k: as_pos[k] for k in METRICS},
    }


def _summary(res, threshold: float, n_images: int) -> dict:
    from orient.vision.evaluate import errors
    from orient.vision.metrics import table

    out = table(res.outcomes, threshold)
    out.update({
        "n_images": n_images, "n_positive_frames": res.n_positive, "frame_kinds": res.kinds,
        "seeds": list(res.seeds), "ms_per_frame": res.ms_per_frame,
        "zona_centre_error_px_median": res.zona_centre_err_px, "zona_axis_error_px_median": res.zona_axis_err_px,
        "errors": errors(res, threshold),
        "apart": _apart(res, threshold),
    })
    return out


def _print_apart(ap: dict) -> None:
    a = ap["alone"]
    print(f"  apart (not in Table I): {ap['n']} frames with a visible polar body 4-12 um out of focus "
          f"({ap['frame_kinds']['gray']} at 4-6 um, {ap['frame_kinds']['defocused']} at 6-12 um): "
          f"detected {a['detected']} ({a['detected_on_it']} on it, {a['detected_elsewhere']} elsewhere)",
          file=sys.stderr)
    print(_row("  Table I + apart as negatives", ap["as_negatives"]), file=sys.stderr)
    print(_row("  Table I + apart as positives", ap["as_positives"]), file=sys.stderr)


def _print_errors(errs: list[dict]) -> None:
    for e in errs:
        dz = "-" if e["defocus_um"] is None else f"{e['defocus_um']:+.1f} um"
        d = "-" if e["dist_px"] is None else f"{e['dist_px']:.0f} px"
        print(f"    error: seed {e['seed']} {e['kind']}, {e['error']}, p {e['p']:.2f}, defocus {dz}, "
              f"candidate to polar body {d}", file=sys.stderr)


def _counts(t: dict) -> str:
    c = t["counts"]
    return f"  TP/FP/TN/FN {c['tp']}/{c['fp']}/{c['tn']}/{c['fn']}"


def run(args: argparse.Namespace) -> int:
    from orient.vision.dataset import evaluation_seeds
    from orient.vision.detector import DEFAULT_MODEL
    from orient.vision.evaluate import evaluate
    from orient.vision.pipeline import VisionPipeline

    if args.images < 1 or args.seed < 0:
        raise InputError("--images must be >= 1 and --seed >= 0")
    seeds = evaluation_seeds(args.seed, args.images)
    ablation_model = args.ablation_model or DEFAULT_MODEL.with_name("polar_body_cnn_unbalanced.pt")
    try:
        pipe = VisionPipeline(args.model, threshold=args.threshold)
        if args.no_stage2:
            pipe.fast.stage2 = None
        abl = None if args.no_ablation else VisionPipeline(ablation_model, threshold=args.threshold,
                                                           exclude_cytoplasm=False)
    except Exception as exc:  # a missing, truncated or foreign weights file
        raise InputError(f"cannot load a model: {exc}") from None
    tty = sys.stderr.isatty()

    def progress(i: int, n: int) -> None:
        if tty and (i % 10 == 0 or i == n):
            print(f"\r  frames {i}/{n}", end="" if i < n else "\n", file=sys.stderr, flush=True)

    print(f"orient eval-detector: seed {args.seed}, {args.images} frames from seed {seeds.start}, "
          f"threshold {args.threshold}, {args.style} style", file=sys.stderr)
    from orient.vision.dataset import render

    cache: dict = {}

    def renderer(seed: int):  # each frame rendered once, for both pipelines
        if seed not in cache:
            cache[seed] = render(seed, style=args.style)
        return cache[seed]

    res = evaluate(pipe, seeds.start, args.images, renderer=renderer, progress=progress)
    out = _summary(res, args.threshold, args.images)
    out.update({"seed": args.seed, "style": args.style, "stage2": pipe.fast.stage2 is not None,
                "paper": {"accuracy": 0.976, "precision": 0.983, "sensitivity": 0.978, "specificity": 0.974,
                          "f1": 0.980, "roc_auc": 0.977, "ablation": {"accuracy": 0.905, "roc_auc": 0.919}}})
    print(_row("balanced, cytoplasm excluded", out) + _counts(out), file=sys.stderr)
    _print_apart(out["apart"])
    _print_errors(out["errors"])
    if abl is not None:
        ra = evaluate(abl, seeds.start, args.images, renderer=renderer, progress=progress)
        ab = _summary(ra, args.threshold, args.images)
        ab.update({"model": str(ablation_model), "exclude_cytoplasm": False})
        out["ablation"] = ab
        print(_row("no balancing, no exclusion", ab) + _counts(ab), file=sys.stderr)
        _print_apart(ab["apart"])
    else:
        out["ablation"] = None
    print(f"  median {res.ms_per_frame:.1f} ms per frame (whole pipeline, 1 thread)", file=sys.stderr)
    if args.json:
        print(json.dumps(_clean(out)))
    met = out["accuracy"] >= PAPER["accuracy"] and (out["roc_auc"] or 0) >= PAPER["roc_auc"]
    return 0 if met else 1
