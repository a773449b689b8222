"""Which frames make Table I (issue 4's mix) and which are scored apart, on real emulator truth."""

from __future__ import annotations

import pytest

from orient.vision.evaluate import EvalResult, FrameRecord, errors, frame_kind


@pytest.mark.parametrize("dz_um, kind", [(0.0, "in_focus"), (3.9, "in_focus"), (-5.0, "gray"), (8.0, "defocused"),
                                         (-11.9, "defocused"), (14.0, "none_visible"), (30.0, "none_visible")])
def test_frame_kind_follows_the_emulators_visibility(dz_um: float, kind: str) -> None:
    """The emulator's truth flags (visible <= 12 um, in focus <= 4 um) decide; the defocus only splits the rest."""
    visible, in_focus = abs(dz_um) <= 12.0, abs(dz_um) <= 4.0
    truth = {"polar_body_defocus_um": dz_um, "polar_body_visible": visible, "polar_body_in_focus": in_focus,
             "polar_body_px": [600.0, 400.0] if visible else None}
    assert frame_kind(truth) == kind


def test_frame_kind_on_emulator_frames() -> None:
    from rig.emulated import render_frame

    for seed in range(1_000_000, 1_000_008):
        _, truth = render_frame(seed)
        kind = frame_kind(truth)
        assert (kind == "none_visible") == (not truth["polar_body_visible"])
        assert (kind == "in_focus") == truth["polar_body_in_focus"]


def _rec(seed: int, kind: str, p: float, near: bool) -> FrameRecord:
    return FrameRecord(seed, kind, 0.0, p, 3.0 if near else 40.0, near)


def test_table_one_is_in_focus_and_none_visible_only() -> None:
    recs = [_rec(1, "in_focus", 0.9, True), _rec(2, "none_visible", 0.1, False), _rec(3, "gray", 0.8, True),
            _rec(4, "defocused", 0.7, True), _rec(5, "none_visible", 0.6, False), _rec(6, "in_focus", 0.2, True)]
    res = EvalResult(recs, (1, 6), 1.0, 0.0, 0.0)
    assert [r.seed for r in res.table_records] == [1, 2, 5, 6]
    assert [r.seed for r in res.apart_records] == [3, 4]
    assert [o.positive for o in res.outcomes] == [True, False, False, True]
    # apart frames counted both ways: a find on a blurred polar body is an FP one way, a TP the other
    assert [(o.positive, o.correct_place) for o in res.apart_outcomes(False)] == [(False, False)] * 2
    assert [(o.positive, o.correct_place) for o in res.apart_outcomes(True)] == [(True, True)] * 2
    assert [(e["seed"], e["error"]) for e in errors(res, 0.33)] == [(5, "false detection"), (6, "missed")]
