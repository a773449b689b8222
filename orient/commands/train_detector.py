"""Train the polar body CNN on the CPU from camera-emulator frames (data generation included).

Renders --images frames (seeds seed*10000 .. seed*10000+N-1, never the evaluation seeds),
cuts balanced patches (the paper's balancing; --no-balancing for the ablation model),
trains with Adam for --epochs (with three rounds of mined hard negatives in between when
balanced), then (balanced only) the second stage (orient/vision/verifier.py) on the
candidates the whole pipeline finds in --stage2-images further frames (seeds
seed*10000+5000 on), and writes the weights with their provenance to --out.
--cnn-from FILE takes the first stage from FILE instead of training it (the same seeds and
defaults give the same first stage either way) and trains only the second stage.
--mine-frames N then goes on training the first stage (FILE's, or the one just trained):
its false local maxima (p >= 0.1, not within ~10 rig px of a visible polar body) on N
look-alike frames (seeds seed*10000+1000 on, 6 look-alikes each) become extra negatives
(8 rotations each, counted --mine-repeat times), added to the --images frames' patches,
for --mine-epochs epochs at --mine-lr. --keep-stage2 keeps FILE's second stage as it is.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Callable

from orient.errors import InputError

EXAMPLE = ("orient train-detector --images 900 --seed 0 --epochs 12 --threads 1 --stage2-images 1500 --mix-bench "
           "--out orient/models/polar_body_cnn.pt")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--images", type=int, default=900, help="emulator frames to train on (default 900)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the frames, the patch sampling and the weights")
    parser.add_argument("--epochs", type=int, default=12, help="passes over the patches (default 12)")
    parser.add_argument("--out", required=True, help="file to write the weights to (.pt)")
    parser.add_argument("--no-balancing", action="store_true",
                        help="ablation: centre pixel only, no rotations, no low-variance dropping, unweighted loss")
    parser.add_argument("--stage2-images", type=int, default=None,
                        help="frames for the second stage's candidates (default 2 x --images, at most 5000)")
    parser.add_argument("--stage2-epochs", type=int, default=20, help="second stage epochs (default 20)")
    parser.add_argument("--no-stage2", action="store_true", help="first stage only (always so with --no-balancing)")
    parser.add_argument("--cnn-from", default=None, help="take the first stage from this weights file, train stage 2")
    parser.add_argument("--mine-frames", type=int, default=0,
                        help="go on training the CNN with look-alike negatives mined on this many frames (default 0)")
    parser.add_argument("--mine-epochs", type=int, default=2, help="epochs of that further training (default 2)")
    parser.add_argument("--mine-lr", type=float, default=5e-4, help="its Adam learning rate (default 5e-4)")
    parser.add_argument("--mine-repeat", type=int, default=1,
                        help="count each mined patch this many times in that training (default 1)")
    parser.add_argument("--keep-stage2", action="store_true", help="with --cnn-from: keep that file's second stage")
    parser.add_argument("--mix-bench", action="store_true",
                        help="render half the frames (CNN and second stage) in the bench style (default: schematic only)")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument("--json", action="store_true", help="print the training summary as JSON on stdout")


def training_start(args: argparse.Namespace) -> range:
    """The frame seeds of `--seed` / `--images` (a pair outside the training block is bad input, named) and torch
    on `--threads`: how every training command starts. An `--out` whose folder does not exist is refused here,
    before minutes of training are spent on weights that could not be written."""
    import torch

    from orient.vision.dataset import training_seeds

    try:
        seeds = training_seeds(args.seed, args.images)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    folder = Path(args.out).resolve().parent
    if not folder.is_dir():
        raise InputError(f"--out {args.out}: folder {folder} does not exist (create it first)")
    torch.set_num_threads(max(1, args.threads))
    return seeds


def run(args: argparse.Namespace) -> int:
    import torch

    import functools

    from orient.vision.dataset import build_patch_set, training_render
    from orient.vision.detector import save_model
    from orient.vision.detector import DEFAULT_CONFIG
    from orient.vision.train import train_detector

    if args.images < 2 or args.epochs < 1:
        raise InputError("--images must be >= 2 and --epochs >= 1")
    if min(args.mine_epochs, args.mine_repeat) < 1 or args.mine_frames < 0 or (args.mine_frames and args.no_balancing):
        raise InputError("--mine-frames must be >= 0, --mine-epochs and --mine-repeat >= 1; mining needs balancing")
    if args.keep_stage2 and not args.cnn_from:
        raise InputError("--keep-stage2 needs --cnn-from")
    seeds = training_start(args)
    tty = sys.stderr.isatty()
    print(f"orient train-detector: seed {args.seed}, {args.images} frames (seeds {seeds.start}..{seeds.stop - 1}), "
          f"{args.epochs} epochs, balancing {'off' if args.no_balancing else 'on'}", file=sys.stderr)
    t0 = time.perf_counter()

    def frames_progress(i: int, n: int) -> None:
        if tty and (i % 20 == 0 or i == n):
            print(f"\r  frames {i}/{n}", end="" if i < n else "\n", file=sys.stderr, flush=True)

    frames: list = []
    stage2 = not (args.no_balancing or args.no_stage2 or args.keep_stage2)
    kept_stage2 = None
    if args.cnn_from:
        cnn, cnn_meta, file_stage2 = _load_cnn(args.cnn_from)
        kept_stage2 = file_stage2 if args.keep_stage2 else None
        if args.keep_stage2 and kept_stage2 is None:
            raise InputError(f"{args.cnn_from} has no second stage to keep")
        meta = {**cnn_meta, "cnn_from": args.cnn_from}
        if not args.keep_stage2:
            meta.pop("stage2", None)
        data = None
    else:
        data = build_patch_set(seeds, balanced=not args.no_balancing, seed=args.seed, progress=frames_progress,
                               keep_frames=frames if not args.no_balancing else None,
                               renderer=functools.partial(training_render, mix_bench=args.mix_bench))
        t_data = time.perf_counter() - t0
        n_pos = int(data.labels.sum())
        print(f"  {len(data.labels)} patches ({n_pos} positive, {len(data.labels) - n_pos} negative) "
              f"in {t_data:.0f} s", file=sys.stderr)
        res = train_detector(data, frames, epochs=args.epochs, seed=args.seed, balanced=not args.no_balancing,
                             config=DEFAULT_CONFIG, progress=lambda msg: print("  " + msg, file=sys.stderr))
        frames.clear()
        cnn = res.model
        meta = {
            "images": args.images, "seed": args.seed, "epochs": args.epochs, "balanced": not args.no_balancing,
            "frame_seeds": [seeds.start, seeds.stop - 1], "patches_drawn": len(data.labels),
            "positive_patches": n_pos, "patches_after_mining": res.n_train + res.n_val,
            "architecture": DEFAULT_CONFIG, "val_patch_accuracy": res.val_accuracy, "val_loss": res.val_loss,
            "data_seconds": round(t_data, 1), "train_seconds": round(res.seconds, 1),
            "mining": "none (ablation)" if args.no_balancing else "3 rounds of mined hard negatives",
            "styles": "schematic + bench (half each)" if args.mix_bench else "schematic",
        }
    if args.mine_frames:
        if data is None:
            data = build_patch_set(seeds, seed=args.seed, progress=frames_progress)
        cnn, meta["lookalike_mining"] = _mine_and_go_on(cnn, data, args, frames_progress)
    del data
    verifier = kept_stage2
    if kept_stage2 is not None:
        meta["stage2"] = {**(meta.get("stage2") or {}), "kept_from": args.cnn_from}
    if stage2:
        verifier, info = _train_stage2(cnn, args, frames_progress)
        meta["stage2"] = info
    elif kept_stage2 is None:
        meta["stage2"] = None
    if args.cnn_from and (stage2 or args.mine_frames or kept_stage2 is None) and meta.pop("calibration", None):
        print(f"  {args.cnn_from}'s temperature is not carried over (its scores are not this model's): "
              f"fit one again with benchmarks/bench_vision_calibration.py --write-into", file=sys.stderr)
    wall = time.perf_counter() - t0
    meta.update({
        "command": f"orient train-detector --images {args.images} --seed {args.seed} --epochs {args.epochs}"
                   + (" --no-balancing" if args.no_balancing else "") + (" --mix-bench" if args.mix_bench else "") + (" --no-stage2" if args.no_stage2 else "")
                   + (f" --stage2-images {args.stage2_images}" if args.stage2_images is not None else "")
                   + (f" --stage2-epochs {args.stage2_epochs}" if args.stage2_epochs != 20 else "")
                   + (f" --cnn-from {args.cnn_from}" if args.cnn_from else "")
                   + (_mining_flags(args) if args.mine_frames else "") + (" --keep-stage2" if args.keep_stage2 else "")
                   + f" --out {args.out}",
        "wall_seconds": round(wall, 1), "threads": args.threads, "torch": str(torch.__version__),
    })
    return training_end(args, meta, wall, lambda: save_model(cnn, args.out, meta, stage2=verifier))


def training_end(args: argparse.Namespace, meta: dict, wall_s: float, save: Callable[[], None]) -> int:
    """Write the weights (`save`; a file that cannot be written is bad input, named), say so, and print `meta` as
    JSON with `--json`: how every training command ends."""
    try:
        save()
    except (OSError, RuntimeError) as exc:  # torch.save raises RuntimeError for some unwritable paths
        raise InputError(f"cannot write {args.out}: {exc}") from None
    print(f"  wrote {args.out} ({wall_s:.0f} s in all)", file=sys.stderr)
    if args.json:
        print(json.dumps(meta))
    return 0


def _mining_flags(args: argparse.Namespace) -> str:
    return (f" --mine-frames {args.mine_frames} --mine-epochs {args.mine_epochs} --mine-lr {args.mine_lr:g}"
            + (f" --mine-repeat {args.mine_repeat}" if args.mine_repeat != 1 else ""))


def _load_cnn(path: str):
    """FILE's CNN (its second stage detached), its provenance, and that second stage's net (or None)."""
    from orient.vision.detector import load_model

    try:
        model, meta = load_model(path)
    except Exception as exc:
        raise InputError(f"cannot load {path}: {exc}") from None
    stage2 = model.stage2.net if model.stage2 is not None else None
    model.stage2 = None
    meta = {("cnn_wall_seconds" if k == "wall_seconds" else k): v for k, v in meta.items()
            if k not in ("command", "cnn_from")}
    return model, meta, stage2


def _mine_and_go_on(cnn, data, args: argparse.Namespace, frames_progress) -> tuple:
    """Mine look-alike negatives with the current CNN, add them to the patches, and go on training it."""
    from orient.vision.train import fine_tune, mine_lookalikes, mining_seeds

    try:
        seeds = mining_seeds(args.seed, args.mine_frames)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    print(f"  look-alike mining on {args.mine_frames} frames (seeds {seeds.start}..{seeds.stop - 1})", file=sys.stderr)
    t0 = time.perf_counter()
    mined = mine_lookalikes(cnn, seeds, progress=frames_progress)
    mined.frame += int(data.frame.max()) + 1
    t_mine = time.perf_counter() - t0
    print(f"  mined {len(mined.labels)} negative patches in {t_mine:.0f} s", file=sys.stderr)
    for _ in range(args.mine_repeat):
        data = data.extend(mined)
    res = fine_tune(cnn, data, epochs=args.mine_epochs, seed=args.seed, lr=args.mine_lr,
                    progress=lambda e, a, l: print(f"  mined epoch {e}/{args.mine_epochs}: validation patch accuracy "
                                                   f"{a:.4f}, loss {l:.4f}", file=sys.stderr))
    return res.model, {"frames": args.mine_frames, "patch_frames": args.images,
                       "frame_seeds": [seeds.start, seeds.stop - 1], "patches": len(mined.labels),
                       "repeat": args.mine_repeat, "epochs": args.mine_epochs, "lr": args.mine_lr,
                       "val_patch_accuracy": res.val_accuracy, "val_loss": res.val_loss,
                       "mine_seconds": round(t_mine, 1), "train_seconds": round(res.seconds, 1)}


def _train_stage2(cnn, args: argparse.Namespace, frames_progress) -> tuple:
    """Candidates of the whole pipeline (first stage only) on fresh training-block frames, then the verifier."""
    import time

    from orient.vision.train import VERIFIER_FRAME_OFFSET, collect_candidates, train_verifier, verifier_seeds

    n = args.stage2_images if args.stage2_images is not None else min(5000, 2 * args.images)
    try:
        seeds = verifier_seeds(args.seed, n)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    print(f"  second stage: candidates on {n} frames (seeds {seeds.start}..{seeds.stop - 1})", file=sys.stderr)
    t0 = time.perf_counter()
    from functools import partial

    from orient.vision.dataset import stage2_render

    cands = collect_candidates(cnn, seeds, renderer=partial(stage2_render, mix_bench=args.mix_bench),
                               progress=frames_progress)
    t_data = time.perf_counter() - t0
    print(f"  {len(cands.labels)} candidates ({int(cands.labels.sum())} correct) in {t_data:.0f} s", file=sys.stderr)
    net, info = train_verifier(cands, epochs=args.stage2_epochs, seed=args.seed,
                               progress=lambda e, a, l: print(f"  stage 2 epoch {e}/{args.stage2_epochs}: validation "
                                                              f"accuracy {a:.4f}, loss {l:.4f}", file=sys.stderr))
    info.update({"images": n, "frame_seeds": [seeds.start, seeds.stop - 1], "frame_offset": VERIFIER_FRAME_OFFSET,
                 "candidates": len(cands.labels), "epochs": args.stage2_epochs, "architecture": net.config,
                 "data_seconds": round(t_data, 1), "train_seconds": info.pop("seconds")})
    return net, info
