"""Replay is exact for every fresh recording (issue 24): sessions recorded on random seeds replay identical.

A property, not a list of references: each run of the suite draws fresh cases (the draw's
seed is printed; `ORIENT_REPLAY_SEED=S` repeats a draw) and records and replays them
through benchmarks/replay_property.py, which runs 50 the same way. Three here, kept fast:
two on the truth stand-in for vision with the polar body in focus (one with a fault from
the emulators' fault tables), one with the shipped CNN on an oocyte whose polar body starts
out of focus (the out-of-plane search, where the CNN's best p steers the centring of a find).
"""

from __future__ import annotations

import os
import random

import pytest

from benchmarks.replay_property import Case, draw_faults, draw_seed, record_and_replay
from orient.recording.session import image_estimate_payload


def _draw() -> tuple[int, random.Random]:
    seed = int(os.environ.get("ORIENT_REPLAY_SEED") or random.SystemRandom().randrange(2**31))
    print(f"replay property draw: ORIENT_REPLAY_SEED={seed}")
    return seed, random.Random(seed)


def _check(case: Case, tmp_path) -> None:
    result = record_and_replay(case, tmp_path / "case.mcap")
    assert result["identical"], f"{case} diverged: {result['first_divergence']}"
    assert result["messages"] > 0   # a fault at initialise ends a run after a few dozen


@pytest.mark.slow
def test_fresh_recordings_replay_identical_truth_vision(tmp_path) -> None:
    seed, rng = _draw()
    plain = Case(seed=draw_seed(rng, "in"), target_oclock=rng.randint(1, 12))
    faulted = Case(seed=draw_seed(rng, "in"), faults=draw_faults(rng), target_oclock=rng.randint(1, 12))
    for i, case in enumerate((plain, faulted)):
        print(f"draw {seed}: {case}")
        (tmp_path / str(i)).mkdir()
        _check(case, tmp_path / str(i))


@pytest.mark.slow
def test_fresh_recording_replays_identical_with_the_shipped_cnn(tmp_path) -> None:
    seed, rng = _draw()
    case = Case(seed=draw_seed(rng, "out"), target_oclock=12, vision="shipped")
    print(f"draw {seed}: {case}")
    _check(case, tmp_path)


def test_an_image_estimate_holds_everything_the_orchestrator_reads() -> None:
    """The CNN's best p steers the search (orient/orchestrator/steps.observe): it is recorded, NaN-free."""
    from types import SimpleNamespace as NS

    est = NS(zona=NS(cx_px=1.0, cy_px=2.0, a_px=3.0, b_px=2.5, angle_deg=10.0),
             polar_body=NS(x_px=4.0, y_px=5.0, p=0.7), orientation_rad=0.5, best_p=0.7123)
    payload = image_estimate_payload(est, 3)
    assert payload["best_p"] == 0.7123 and payload["index"] == 3
    assert image_estimate_payload(NS(zona=None, polar_body=None), 0)["best_p"] is None
