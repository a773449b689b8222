"""The reference sessions of recordings/ (issue 7), and the stand-in for vision they were made with.

    python tests/recording_cases.py [--out recordings] [--vision shipped|truth] [NAME ...]

re-records them, with the shipped VisionPipeline (as `orient run`), or `TruthVision`
when the CNN cannot be loaded: a test double handing the orchestrator the emulator's own
ellipse and polar body for the frame (the recording names its estimator in
`session.estimator`). The tests record fresh sessions with `TruthVision` (fast). Replay
feeds the recorded estimates back, so a recording checks everything from the estimate
to the bytes on the wire either way.

Frames are kept small in the references (a documented choice): JPEG quality 50 at a
quarter of the size, every 10th frame; every grab is still listed on /camera/frame.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from rig.emulated import TruthVision  # noqa: E402,F401  (re-exported for the tests)
from rig.recorder import FrameEncoding  # noqa: E402

REFERENCE_FRAMES = FrameEncoding(format="jpeg", quality=50, scale=0.25, every=10)
TARGET_RAD = math.pi / 2   # 12 o'clock

# name: (what happened, keyword arguments of record_emulated)
CASES: dict[str, tuple[str, dict]] = {
    "lqr_seed5": ("LQR run to 12 o'clock on the default oocyte", {"seed": 5, "controller": "lqr"}),
    "pid_seed5": ("PID run to 12 o'clock on the default oocyte, at most 4 cycles",
                  {"seed": 5, "controller": "pid", "settings": {"cycle": {"max_cycles": 4}}}),
    "slip_none_seed5": ("no update (d' = d) on the soft, slippery oocyte: the pipette slips",
                        {"seed": 5, "controller": "none", "scenario": "soft_slippery",
                         "settings": {"cycle": {"max_cycles": 3}}}),
    "fault_injection_seed5": ("the injection manipulator answers with errors: the run ends in fault",
                              {"seed": 5, "controller": "lqr", "faults": {"injection": {"error_replies": 5}}}),
}


def record_case(name: str, path: Path, **overrides) -> dict:
    """Record one reference case to `path`; the run's summary."""
    from orient.orchestrator.settings import RunSettings
    from orient.recording import record_emulated

    _, kwargs = CASES[name]
    kwargs = {"target_rad": TARGET_RAD, "frames": REFERENCE_FRAMES, "estimator": TruthVision, **kwargs, **overrides}
    seed = kwargs.pop("seed")
    kwargs["settings"] = RunSettings.from_dict(kwargs.get("settings", {}))
    return record_emulated(path, seed, **kwargs)


def shipped_vision_missing() -> str | None:
    """Why the shipped VisionPipeline cannot be loaded, or None."""
    try:
        from orient.vision.pipeline import VisionPipeline

        VisionPipeline()
    except Exception as exc:  # noqa: BLE001
        return f"{type(exc).__name__}: {exc}"
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "recordings"))
    parser.add_argument("--vision", choices=("shipped", "truth"), default="shipped",
                        help="the shipped VisionPipeline (default; truth stand-in if it cannot load) or TruthVision")
    parser.add_argument("names", nargs="*", default=list(CASES))
    args = parser.parse_args(argv)
    why = shipped_vision_missing() if args.vision == "shipped" else "asked for"
    if why:
        print(f"vision: TruthVision stand-in ({why})", file=sys.stderr)
    for name in args.names:
        path = Path(args.out) / f"{name}.mcap"
        s = record_case(name, path, **({} if why else {"estimator": None}))
        print(f"{path}: {path.stat().st_size / 1024:.0f} kB, reached={s['reached']} fault={s['fault']} "
              f"cycles={s['cycles']} steps={s['steps']} sim {s['sim_time_s']:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
