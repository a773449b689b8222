"""The `orient` console script: one sub-command per module in `orient.commands`.

Conventions (see design/cli.md): `--json` prints one JSON document on stdout and
nothing else there; human text and progress go to stderr. Exit status: 0 done and
succeeded, 1 goal not met, 2 bad usage or bad input, 3 a device or fault ended the run.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from orient import __version__
from orient.errors import InputError

EXIT_OK, EXIT_GOAL_NOT_MET, EXIT_BAD_INPUT, EXIT_DEVICE = 0, 1, 2, 3

# name -> (module under orient.commands, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "run": ("run", "orient one oocyte: emulated bench by default, --rig FILE for a real one"),
    "check": ("check", "check a rig's wiring against its rig file (identify each port; never moves)"),
    "calibrate": ("calibrate", "calibrate the camera against the stage and the manipulators against the bench"),
    "emulate": ("emulate", "serve the emulated devices on ptys for any serial program"),
    "render": ("render", "write one emulated frame and its ground truth"),
    "analyze": ("analyze", "zona ellipse, cytoplasm, polar body and orientation of images"),
    "train-detector": ("train_detector", "train the polar body CNN from emulator frames"),
    "train-centre": ("train_centre", "train the polar body centre regressor from emulator frames"),
    "eval-detector": ("eval_detector", "the paper's Table I on fresh emulator frames"),
    "gains": ("gains", "the LQR gains for given weights"),
    "replay": ("replay", "re-drive a recording, report identical or the first divergence"),
    "report": ("report", "the paper's Fig. 8 panels for one recorded session"),
    "experiment": ("experiment", "the paper's protocol over many oocytes and controllers"),
    "sweep": ("sweep", "the protocol over a grid or random draws of the design's parameters"),
    "bench": ("bench", "the performance figures beside their references"),
}


def _load(module_name: str):
    try:
        return importlib.import_module(f"orient.commands.{module_name}")
    except ModuleNotFoundError as exc:
        if exc.name == f"orient.commands.{module_name}":
            return None
        raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="orient",
        description="Rotate a mouse oocyte until its polar body sits at the target orientation.",
    )
    parser.add_argument("--version", action="version", version=f"oocyte-orient {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        module = _load(module_name)
        epilog = getattr(module, "EXAMPLE", None) if module else None
        p = sub.add_parser(
            name,
            help=help_text,
            description=getattr(module, "__doc__", None) or help_text,
            epilog=f"example:\n  {epilog}" if epilog else None,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        if module is None:
            p.set_defaults(_module=None, _name=name)
            p.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
        else:
            module.add_arguments(p)
            p.set_defaults(_module=module, _name=name)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    if args._module is None:
        print(f"orient {args._name}: not implemented yet in this version ({__version__}).", file=sys.stderr)
        return EXIT_BAD_INPUT
    from rig.errors import DeviceError

    try:
        return int(args._module.run(args) or 0)
    except InputError as exc:
        print(f"orient {args._name}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except DeviceError as exc:
        print(f"orient {args._name}: device error: {exc}", file=sys.stderr)
        return EXIT_DEVICE
    except KeyboardInterrupt:
        print(f"orient {args._name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
