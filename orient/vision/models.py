"""The trained models a run's settings name (`[vision]`), each loaded once per process and shared by its pipelines.

A bare file name is one of orient/models (`polar_body_cnn.pt`, `polar_body_cnn_schematic.pt`, ...); anything with a
folder in it is a path. The experiment's workers, `orient run` and a recording's session all build their vision
from these, so a study that wants another detector changes a setting, not code.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"


def model_path(name: str | Path) -> Path:
    """Where a model named in the settings lives; a clear error when nothing is there."""
    p = Path(name)
    path = MODELS_DIR / p if p.parent == Path(".") and not p.is_absolute() else p
    if not path.is_file():
        raise FileNotFoundError(f"vision model {str(name)!r}: no file at {path}")
    return path


@functools.lru_cache(maxsize=8)
def detector(name: str) -> tuple[Any, dict]:
    """The polar body CNN named (and its file's provenance), loaded once per process (inference only)."""
    from orient.vision.detector import load_model

    return load_model(model_path(name))


def centre(name: str) -> Any:
    """The polar body centre regressor named, loaded once per process (inference only; `polar_body_centre.shared`,
    the cache the pipeline's default uses too)."""
    from orient.vision import polar_body_centre as pbc

    return pbc.shared(model_path(name))


def pipeline(detector_model: str, centre_model: str | None) -> Any:
    """A fresh vision pipeline (its own tracking state) on the shared models the settings name."""
    from orient.vision.pipeline import VisionPipeline

    model, meta = detector(detector_model)
    pipe = VisionPipeline(model, refine_polar_body_centre=False if centre_model is None else centre(centre_model))
    pipe.meta = meta
    return pipe
