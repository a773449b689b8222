"""Train the polar body centre regressor (orient/vision/polar_body_centre.py) on the CPU from emulator frames.

Renders --images frames (seeds seed*10000 .. seed*10000+N-1, never the evaluation seeds), half in
the bench style (seed // 2 odd), each with its polar body within 6° of the equator so that most
are in focus; on --hard-fraction of them the body is drawn from the large, elongated, lobed corner
the regressor misread (polar_body_centre.HARD_BODY), on --near-tip-fraction the injection tip presses
beside it; cuts --per-frame crops around candidates drawn within 4 µm of each visible body's
true centre; trains for --epochs; writes the weights with their provenance to --out.
"""

from __future__ import annotations

import argparse
import sys
import time

from orient.errors import InputError

EXAMPLE = "orient train-centre --images 2800 --seed 53 --epochs 15 --out orient/models/polar_body_centre.pt"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--images", type=int, default=2800, help="emulator frames to train on (default 2800)")
    parser.add_argument("--seed", type=int, default=53, help="seed of the frames, the crops and the weights")
    parser.add_argument("--per-frame", type=int, default=6, help="crops per visible polar body (default 6)")
    parser.add_argument("--epochs", type=int, default=15, help="passes over the crops (default 15)")
    parser.add_argument("--hard-fraction", type=float, default=0.4,
                        help="share of frames whose polar body is large, elongated and lobed (default 0.4)")
    parser.add_argument("--near-tip-fraction", type=float, default=0.3,
                        help="share of frames with the injection tip beside the polar body (default 0.3)")
    parser.add_argument("--out", required=True, help="file to write the weights to (.pt)")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    parser.add_argument("--json", action="store_true", help="print the training summary as JSON on stdout")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from orient.commands.train_detector import training_end, training_start
    from orient.vision import polar_body_centre as pc
    from rig.emulated import render_frame

    if args.images < 2 or args.epochs < 1 or args.per_frame < 1:
        raise InputError("--images must be >= 2, --epochs and --per-frame >= 1")
    for name in ("hard_fraction", "near_tip_fraction"):
        if not 0.0 <= getattr(args, name) <= 1.0:
            raise InputError(f"--{name.replace('_', '-')} {getattr(args, name)}: a share of the frames, 0..1")
    seeds = training_start(args)
    print(f"orient train-centre: seed {args.seed}, {args.images} frames (seeds {seeds.start}..{seeds.stop - 1}), "
          f"{args.per_frame} crops a body, {args.epochs} epochs", file=sys.stderr)
    t0 = time.perf_counter()

    def frames():
        for i, s in enumerate(seeds):
            if i % 100 == 0:
                print(f"  frames {i}/{len(seeds)}", file=sys.stderr, flush=True)
            rng = np.random.default_rng([s, 31])
            style = "bench" if (s // 2) % 2 else "schematic"
            body, near_tip = pc.training_polar_body(rng, args.hard_fraction, args.near_tip_fraction)
            tip = {"tip_near_polar_body_deg": pc.NEAR_TIP_SPREAD_DEG} if near_tip else {}
            yield render_frame(s, style=style, polar_body=body, **tip)

    crops, targets = pc.training_samples(frames(), args.per_frame, np.random.default_rng(args.seed))
    t_data = time.perf_counter() - t0
    print(f"  {len(crops)} crops in {t_data:.0f} s", file=sys.stderr)
    losses: list[float] = []

    def progress(epoch: int, loss: float) -> None:
        losses.append(loss)
        print(f"  epoch {epoch + 1}/{args.epochs}: loss {loss:.4f} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)

    model = pc.train(crops, targets, epochs=args.epochs, seed=args.seed, progress=progress)
    wall = time.perf_counter() - t0
    meta = {"images": args.images, "seed": args.seed, "per_frame": args.per_frame, "epochs": args.epochs,
            "hard_fraction": args.hard_fraction, "near_tip_fraction": args.near_tip_fraction,
            "frame_seeds": [seeds.start, seeds.stop - 1], "crops": len(crops), "final_loss": losses[-1],
            "styles": "schematic + bench (half each)", "data_seconds": round(t_data, 1),
            "wall_seconds": round(wall, 1), "threads": args.threads, "torch": str(torch.__version__),
            "command": f"orient train-centre --images {args.images} --seed {args.seed} --per-frame {args.per_frame} "
                       f"--epochs {args.epochs} --hard-fraction {args.hard_fraction} "
                       f"--near-tip-fraction {args.near_tip_fraction} --out {args.out}"}
    return training_end(args, meta, wall, lambda: pc.save(model, args.out, meta))
