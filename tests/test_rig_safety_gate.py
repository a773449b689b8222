"""The rig owns the injection manipulator's safety: every command, through every path
(move_to, move_by, withdraw along the approach axis, the controller's command_tip with or
without a depth), passes the rig's gate, which refuses a move past a limit of the rig
configuration's `[safety]` / workspace, names the limit, and lets no motion byte leave."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from rig.emulated import open_emulated_rig
from rig.errors import SafetyLimitError


@pytest.fixture(scope="module")
def bench():
    with open_emulated_rig(2) as bench:
        bench.rig.initialise()
        yield bench


def _paths(rig):
    """Every way a command reaches the injection manipulator, each taking a bench-frame target."""
    frame, m = rig.frames["injection"], rig.injection

    def move_to(p):
        m.move_to(frame.to_axes(p))

    def move_by(p):
        here = frame.to_bench(m.position())
        m.move_by({axis: b - h for axis, b, h in zip("xyz", p, here)})

    def command_tip(p, depth=None):
        from orient.orchestrator import steps

        ctx = SimpleNamespace(rig=rig, clock=rig.clock, tip_um=None, tip_path=[])
        steps.command_tip(ctx, p, depth)

    return {"move_to": move_to, "move_by": move_by, "command_tip": command_tip}


def _motion_bytes(rig, sent_before: int) -> bytes:
    return b"".join(rig.transports["injection"].sent[sent_before:])


@pytest.fixture
def sent(bench):
    """Every request the injection port writes, from now on."""
    t = bench.rig.transports["injection"]
    t.sent = []
    tap = lambda port, direction, data, t_s: t.sent.append(data) if direction == "tx" else None  # noqa: E731
    t.taps.append(tap)
    yield t.sent
    t.taps.remove(tap)


def _no_motion(sent: list[bytes]) -> None:
    assert not any(b" la " in s or s.rstrip().endswith(b" m") for s in sent), sent


@pytest.mark.parametrize("path", ["move_to", "move_by", "command_tip"])
@pytest.mark.parametrize("axis, value, named", [(0, 5000.0, r"\bx\b.*workspace"), (0, -400.0, r"\bx\b.*workspace"),
                                                 (1, 900.0, r"\by\b.*workspace"), (1, -900.0, r"\by\b.*workspace"),
                                                 (2, 500.0, r"\bz\b.*workspace"), (2, -500.0, r"\bz\b.*workspace"),
                                                 (2, math.nan, r"\bz\b.*workspace")])
def test_every_path_refuses_a_target_outside_the_workspace(bench, sent, path, axis, value, named) -> None:
    rig = bench.rig
    target = list(rig.frames["injection"].to_bench(rig.injection.position()))
    target[axis] = value
    with pytest.raises(SafetyLimitError, match=named):
        _paths(rig)[path](tuple(target))
    _no_motion(sent)


def test_withdraw_along_the_approach_axis_is_checked_in_the_bench_frame(bench, sent) -> None:
    rig = bench.rig
    with pytest.raises(SafetyLimitError, match="workspace"):
        rig.injection.withdraw(2000.0)            # only the approach axis moves: its tip leaves the box
    _no_motion(sent)
    assert any("injection" in r and "workspace" in r for r in rig.limits.refusals)


def test_a_push_past_the_indentation_ceiling_is_refused(bench, sent) -> None:
    rig = bench.rig
    here = rig.frames["injection"].to_bench(rig.injection.position())
    with pytest.raises(SafetyLimitError, match="indentation .* above the ceiling"):
        _paths(rig)["command_tip"](here, rig.limits.indentation_ceiling_um + 0.01)
    _no_motion(sent)


def test_a_speed_above_the_ceiling_refuses_every_command(bench, sent) -> None:
    rig = bench.rig
    m = rig.injection
    saved = m.speed_sp
    m.speed_sp = int(saved * rig.limits.speed_ceiling_um_s / m.speed_um_s) + 50   # past the ceiling
    try:
        here = rig.frames["injection"].to_bench(m.position())
        for name, path in _paths(rig).items():
            with pytest.raises(SafetyLimitError, match="speed .* above the ceiling"):
                path((here[0] + 5.0, here[1], here[2]))
        with pytest.raises(SafetyLimitError, match="speed"):
            m.withdraw(5.0)
    finally:
        m.speed_sp = saved
    _no_motion(sent)
    here = rig.frames["injection"].to_bench(m.position())
    _paths(rig)["move_to"]((here[0] + 5.0, here[1], here[2]))   # within the limits: it goes
