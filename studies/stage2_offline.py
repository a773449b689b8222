"""Second-stage (verifier) experiments in minutes: first-stage candidates cached once, verifiers trained and scored offline.

    .venv/bin/python studies/stage2_offline.py collect --train 5000 1500 /tmp/tr5000.pkl
    .venv/bin/python studies/stage2_offline.py collect --eval 50 /tmp/e50.pkl      # selection block, 300 Table-I frames
    .venv/bin/python studies/stage2_offline.py collect --eval 50 --model FILE /tmp/e50_m.pkl   # another first stage
    .venv/bin/python studies/stage2_offline.py score --train /tmp/tr5000.pkl --eval /tmp/e50.pkl [--epochs 20] [--seed 0]
    .venv/bin/python studies/stage2_offline.py score --model orient/models/polar_body_cnn.pt --eval /tmp/e50.pkl

`collect` runs the whole pipeline (first stage only, as train.collect_candidates does) on
each frame and keeps its candidates (crop, p_cnn, label as collect_candidates gives it,
distance to the polar body in rig px) with the frame's kind and normalisation, its scale,
the polar body's truth and the pipeline's zona and cytoplasm (working px; studies/lookalike_study.py
uses them). --model FILE: another weights file's first stage. Training
frames are dataset.stage2_render's (seeds as train.verifier_seeds gives them); evaluation
frames are dataset.render's from dataset.evaluation_seeds(seed) on until 300 Table-I frames.
`score` trains a verifier exactly as train.train_verifier (or takes a model's own second
stage) and scores the cached evaluation frames with CoarseToFineDetector.rescore's rule and
evaluate.py's counting, so its Table-I figures are those of `orient eval-detector` on the
same block (checked on seeds 50 and 100 with the shipped model, frame for frame). Used
for the experiments in orient/models/MODEL_CARD.md; never point --eval at seed 0 to choose.
"""

from __future__ import annotations

import argparse
import math
import pickle
import sys
import time

import numpy as np


def collect(seeds_or_block: tuple[str, int, int], out: str, model: str | None = None) -> None:
    """Cache every frame's first-stage candidates (see the module docstring); `model`: whose CNN (default shipped)."""
    import torch

    from orient.vision.dataset import CLEARLY_DEFOCUSED_UM, evaluation_seeds, render, stage2_render, truth_to_work
    from orient.vision.evaluate import TABLE_KINDS, frame_kind
    from orient.vision.geometry import RIG_UM_PER_PX, to_work
    from orient.vision.metrics import TOL_PX_RIG
    from orient.vision.pipeline import VisionPipeline
    from orient.vision.train import GRAY_NEAR_PX
    from orient.vision.verifier import crop_at

    torch.set_num_threads(1)
    mode, a, b = seeds_or_block
    pipe = VisionPipeline(model=model, threads=None)
    pipe.fast.stage2 = None
    renderer = stage2_render if mode == "train" else render
    s = a if mode == "train" else evaluation_seeds(a, 1).start
    frames, n_table, t0 = [], 0, time.perf_counter()
    while (s < a + b) if mode == "train" else (n_table < 300):
        frame, truth = renderer(s)
        um, kind = float(truth["um_per_px"]), frame_kind(truth)
        pipe.reset()
        est = pipe.estimate(frame, um)
        ft = truth_to_work(truth)
        work = to_work(frame, ft.scale)
        tol = TOL_PX_RIG * RIG_UM_PER_PX / um * ft.scale
        rec = {"seed": s, "kind": kind, "stats": pipe.fast.last_stats, "cands": [], "um": um, "scale": ft.scale,
               "defocus": truth.get("polar_body_defocus_um"), "pb_rig": truth.get("polar_body_px"), "pbw": ft.polar_body,
               "zona": None if est.zona is None else est.zona.scaled(ft.scale),      # working px
               "cyto": None if est.cytoplasm is None else est.cytoplasm.scaled(ft.scale)}
        kept: list[tuple[float, float]] = []
        for d in pipe.fast.last_candidates:
            if not math.isfinite(d.x_px):
                continue
            dup = any(math.hypot(d.x_px - x, d.y_px - y) < 2.0 for x, y in kept)
            kept += [] if dup else [(d.x_px, d.y_px)]
            dist = math.hypot(d.x_px - ft.polar_body[0], d.y_px - ft.polar_body[1]) if ft.polar_body else math.inf
            if kind == "in_focus" and dist <= tol:
                label = 1
            elif dist <= GRAY_NEAR_PX and (kind == "in_focus" or (kind == "gray"
                                                                  and abs(ft.defocus_um) < CLEARLY_DEFOCUSED_UM)):
                label = -1   # left out of training, as collect_candidates does
            else:
                label = 0
            rec["cands"].append({"x": d.x_px, "y": d.y_px, "p": d.p_cnn, "dup": dup, "label": label,
                                 "rig_dist": dist / ft.scale * um / RIG_UM_PER_PX if ft.polar_body else None,
                                 "crop": crop_at(work, d.x_px, d.y_px)})
        frames.append(rec)
        n_table += kind in TABLE_KINDS
        s += 1
    with open(out, "wb") as f:
        pickle.dump(frames, f)
    print(f"{out}: {len(frames)} frames (seeds {frames[0]['seed']}..{s - 1}) in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)


def candidate_set(frames: list[dict]):
    """The cached training candidates as a train.CandidateSet (duplicates and unlabelled ones left out)."""
    from orient.vision.train import CandidateSet

    rows = [(c, r["stats"], i) for i, r in enumerate(frames) for c in r["cands"] if not c["dup"] and c["label"] >= 0]
    return CandidateSet(np.stack([c["crop"] for c, _, _ in rows]), np.array([s for _, s, _ in rows], np.float32),
                        np.array([c["p"] for c, _, _ in rows], np.float32),
                        np.array([c["label"] for c, _, _ in rows], np.float32), np.array([i for *_, i in rows], np.int32))


def best_candidates(frames: list[dict], net):
    """(record, best candidate or None, its p) for each cached Table-I frame, with verifier `net`
    (p = min(p_cnn, sqrt(q)), the rule of CoarseToFineDetector.rescore; `net` None: the CNN alone)."""
    import torch

    from orient.vision.evaluate import TABLE_KINDS
    from orient.vision.verifier import inputs

    for r in frames:
        if r["kind"] not in TABLE_KINDS:
            continue
        best_p, best = 0.0, None
        if r["cands"]:
            if net is None:
                q = np.ones(len(r["cands"]), np.float32)
            else:
                st = np.tile(np.array(r["stats"], np.float32), (len(r["cands"]), 1))
                x, s = inputs(np.stack([c["crop"] for c in r["cands"]]), st, np.array([c["p"] for c in r["cands"]]))
                with torch.inference_mode():
                    q = torch.sigmoid(net(x, s)).numpy()
            for c, qi in zip(r["cands"], q):
                p = min(c["p"], math.sqrt(float(qi)))
                if p > best_p:
                    best_p, best = p, c
        yield r, best, best_p


def table_one(frames: list[dict], net, threshold: float = 0.33) -> tuple[dict, list[tuple[int, str, float]]]:
    """Table I of cached evaluation frames with verifier `net` (p = min(p_cnn, sqrt(q)), best candidate), and its errors."""
    from orient.vision.metrics import TOL_PX_RIG, FrameOutcome, table

    outs, errs = [], []
    for r, best, best_p in best_candidates(frames, net):
        pos = r["kind"] == "in_focus"
        near = best is not None and best["rig_dist"] is not None and best["rig_dist"] <= TOL_PX_RIG
        outs.append(FrameOutcome(pos, best_p, near and pos))
        hit = best_p >= threshold
        if (pos and not (hit and near)) or (not pos and hit):
            errs.append((r["seed"], r["kind"], round(best_p, 3)))
    return table(outs, threshold), errs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    g = c.add_mutually_exclusive_group(required=True)
    g.add_argument("--train", nargs=2, type=int, metavar=("FIRST_SEED", "N"))
    g.add_argument("--eval", type=int, metavar="EVAL_SEED")
    c.add_argument("--model", default=None, help="the first stage (CNN) of this weights file (default: shipped)")
    c.add_argument("out")
    sc = sub.add_parser("score")
    sc.add_argument("--train", nargs="*", default=[], help="cached training frames (train a verifier on them)")
    sc.add_argument("--model", default=None, help="or score this weights file's own second stage")
    sc.add_argument("--eval", nargs="+", required=True, help="cached evaluation blocks")
    sc.add_argument("--epochs", type=int, default=20)
    sc.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.cmd == "collect":
        collect(("train", *args.train) if args.train else ("eval", args.eval, 0), args.out, args.model)
        return 0
    import torch

    torch.set_num_threads(1)
    if args.model:
        from orient.vision.detector import load_model

        net = load_model(args.model)[0].stage2.net
    else:
        from orient.vision.train import train_verifier

        frames = [f for p in args.train for f in pickle.load(open(p, "rb"))]
        cs = candidate_set(frames)
        net, info = train_verifier(cs, epochs=args.epochs, seed=args.seed)
        print(f"trained on {len(cs.labels)} candidates ({int(cs.labels.sum())} correct) in {info['seconds']} s")
    for p in args.eval:
        t, errs = table_one(pickle.load(open(p, "rb")), net)
        k = t["counts"]
        print(f"{p}: accuracy {t['accuracy']:.3f} ROC AUC {t['roc_auc']:.3f} PR AUC {t['pr_auc']:.3f} "
              f"TP/FP/TN/FN {k['tp']}/{k['fp']}/{k['tn']}/{k['fn']}  errors {errs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
