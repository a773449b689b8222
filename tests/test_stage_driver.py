"""The PriorStage driver against the emulated ProScan, over a real pty, on the simulated clock."""

from __future__ import annotations

import random

import pytest

from firmware_emulator.clock import SimClock
from firmware_emulator.prior_proscan import ProScanFirmware, ProScanOptions
from firmware_emulator.pty_port import DeviceServer, FaultPlan
from rig.emulated import connect_emulated_port
from rig.errors import DeviceError, DeviceReportedError, DeviceTimeout, ProtocolError, SafetyLimitError
from rig.stage import PriorStage


class Rig:
    def __init__(self, tmp_path, options: ProScanOptions | None = None, **stage_kwargs) -> None:
        self.clock = SimClock()
        self.fw = ProScanFirmware(self.clock, options)
        self.commands: list[bytes] = []
        handle = self.fw.handle_line
        self.fw.handle_line = lambda line: (self.commands.append(line), handle(line))[1]
        self.server = DeviceServer("stage", self.fw, link_dir=tmp_path)
        self.transport = connect_emulated_port(self.server, self.clock, name="stage", baudrate=9600)
        self.stage = PriorStage(self.transport, **stage_kwargs)

    def close(self) -> None:
        self.transport.close()
        self.server.close()


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


@pytest.fixture
def make_rig(tmp_path):
    made: list[Rig] = []

    def make(options: ProScanOptions | None = None, **kwargs) -> Rig:
        r = Rig(tmp_path / str(len(made)), options, **kwargs)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def move_time_s(distance_um: float, speed_um_s: float = 5000.0, accel_um_s2: float = 25000.0) -> float:
    if distance_um <= speed_um_s**2 / accel_um_s2:
        return 2 * (distance_um / accel_um_s2) ** 0.5
    return distance_um / speed_um_s + speed_um_s / accel_um_s2


def test_initialise_forces_standard_mode_and_sets_resolution(make_rig) -> None:
    r = make_rig(ProScanOptions(compatibility_mode=1, initial_sms=150), resolution_um=0.1, speed_percent=None)
    state = r.stage.initialise()
    assert state.version == "103" and state.resolution_um == pytest.approx(0.1)
    assert state.speed_percent == 100  # above 100 is clamped, as Micro-Manager does
    assert r.fw.comp == 0 and r.fw.resolution_um == pytest.approx(0.1) and r.fw.sms == 100
    assert r.commands[:2] == [b"COMP,0", b"VERSION"]
    assert r.stage.stage_info().microsteps_per_micron == 25


def test_move_to_blocks_until_the_end_of_the_move(rig) -> None:
    rig.stage.initialise()
    t0 = rig.clock.now()
    rig.stage.move_to(3000.0, -4000.0)
    assert rig.clock.now() - t0 >= move_time_s(5000.0) - 1e-9
    assert rig.clock.now() - t0 < move_time_s(5000.0) + 0.1
    assert rig.stage.position() == pytest.approx((3000.0, -4000.0))
    assert rig.fw.position_um()[:2] == pytest.approx((3000.0, -4000.0))
    rig.stage.move_by(-1000.0, 500.0)
    assert rig.stage.position() == pytest.approx((2000.0, -3500.0))


def test_user_units_on_the_wire(make_rig) -> None:
    r = make_rig(resolution_um=0.1)
    r.stage.initialise()
    r.stage.move_to(12.34, 5.0)
    assert b"G,123,50" in r.commands
    assert r.stage.position() == pytest.approx((12.3, 5.0))
    assert r.fw.position_um()[:2] == pytest.approx((12.3, 5.0))


def test_wait_false_then_wait_idle_and_queries_during_the_move(rig) -> None:
    rig.stage.initialise()
    rig.stage.move_to(10000.0, 0.0, wait=False)
    rig.clock.sleep(1.0)
    assert rig.stage.is_moving()
    x, _ = rig.stage.position()
    assert 0 < x < 10000
    rig.stage.wait_idle()
    assert not rig.stage.is_moving()
    assert rig.stage.position() == pytest.approx((10000.0, 0.0))
    assert rig.stage._owed_r == 0  # the move's R was accounted for


def test_stop_during_a_move(rig) -> None:
    rig.stage.initialise()
    rig.stage.move_to(20000.0, 0.0, wait=False)
    rig.clock.sleep(0.5)
    rig.stage.stop()
    x, _ = rig.stage.position()
    rig.clock.sleep(10.0)
    assert rig.stage.position()[0] == pytest.approx(x) and not rig.stage.is_moving()
    rig.stage.move_to(0.0, 0.0)  # and the stage is usable again
    assert rig.stage.position() == (0.0, 0.0)


def test_controlled_stop_then_wait_idle(rig) -> None:
    rig.stage.initialise()
    rig.stage.move_to(20000.0, 0.0, wait=False)
    rig.clock.sleep(1.0)
    rig.stage.stop(controlled=True)
    rig.stage.wait_idle()
    assert 0 < rig.stage.position()[0] < 20000


def test_extra_R_after_stop_is_survived(make_rig) -> None:
    r = make_rig(ProScanOptions(extra_r_after_stop=True))
    r.stage.initialise()
    r.stage.move_to(20000.0, 0.0, wait=False)
    r.clock.sleep(0.5)
    r.stage.stop()
    assert not r.stage.is_moving()
    r.stage.move_to(100.0, 100.0)
    assert r.stage.position() == (100.0, 100.0)


def test_R_at_once_firmware_still_waits_for_the_end(make_rig) -> None:
    r = make_rig(ProScanOptions(r_at_end_of_move=False))
    r.stage.initialise()
    t0 = r.clock.now()
    r.stage.move_to(5000.0, 0.0)
    assert r.clock.now() - t0 >= move_time_s(5000.0) - 1e-9
    assert r.stage.position() == (5000.0, 0.0)


def test_device_error_carries_code_and_text(rig) -> None:
    rig.stage.initialise()
    rig.fw.faults = FaultPlan(error_replies=rig.stage.retry.attempts)  # E,4 (unparsed: retried) every time
    with pytest.raises(DeviceReportedError) as info:
        rig.stage.position()
    assert info.value.code == 4 and info.value.text == "STRING PARSE" and "stage" in str(info.value)
    assert rig.stage.position() == (0.0, 0.0)


def test_a_request_the_controller_could_not_parse_is_retried(rig) -> None:
    rig.stage.initialise()
    rig.fw.faults = FaultPlan(error_replies=1)
    assert rig.stage.position() == (0.0, 0.0)
    assert rig.transport.retries == 1


def test_queue_full_and_redefine_while_moving_are_device_errors(rig) -> None:
    rig.stage.initialise()
    for i in range(101):
        rig.stage.move_by(1.0, 0.0, wait=False)
    with pytest.raises(DeviceReportedError) as info:
        rig.stage.move_by(1.0, 0.0)
    assert info.value.code == 18 and info.value.text == "QUEUE FULL"
    with pytest.raises(DeviceReportedError) as info:
        rig.stage.redefine_position(0.0, 0.0)
    assert info.value.code == 2
    rig.stage.wait_idle(timeout_s=60.0)
    assert rig.stage.position() == (101.0, 0.0)
    rig.stage.redefine_position(0.0, 0.0)
    assert rig.stage.position() == (0.0, 0.0)


def test_an_earlier_refused_move_is_raised_at_the_next_call(rig) -> None:
    rig.stage.initialise()
    rig.stage.position()  # so that the move needs no query first
    rig.fw.faults = FaultPlan(error_replies=1)
    rig.stage.move_to(100.0, 0.0, wait=False)
    rig.clock.sleep(0.0)  # settle: the emulator has handled the move
    rig.fw.faults = FaultPlan()
    with pytest.raises(DeviceReportedError, match="earlier move"):
        rig.stage.position()
    assert rig.stage.position() == (0.0, 0.0)


def test_garbage_before_a_request_is_discarded(rig) -> None:
    rig.stage.initialise()
    with rig.fw.lock:
        rig.fw.send(b"\x00garbage\rmore junk")
    assert rig.stage.position() == (0.0, 0.0)


def test_unparsable_reply_is_a_protocol_error_naming_port_and_exchange(rig) -> None:
    rig.stage.initialise()
    rig.fw.faults = FaultPlan(corrupt_prob=1.0, seed=3)
    with pytest.raises((ProtocolError, DeviceTimeout)) as info:
        rig.stage.position()
    assert "stage" in str(info.value) and "PS" in str(info.value)
    assert rig.commands.count(b"PS") == rig.stage.retry.attempts  # an idempotent query: retried, bounded
    rig.fw.faults = FaultPlan()
    assert rig.stage.position() == (0.0, 0.0)


def test_a_lost_reply_to_a_query_is_retried_and_counted(rig) -> None:
    rig.stage.initialise()
    seed = next(s for s in range(1000)
                if (rng := random.Random(s)).random() < 0.5 and rng.random() >= 0.5)
    rig.fw.faults = FaultPlan(drop_prob=0.5, seed=seed)
    assert rig.stage.position() == (0.0, 0.0)
    assert rig.commands.count(b"PS") == 2
    assert rig.transport.retries == 1


def _pattern_seed(pattern: str, p: float = 0.5) -> int:
    """A FaultPlan seed whose first replies are dropped ('x') or pass ('.') as `pattern` says."""
    return next(s for s in range(200000)
                if (lambda r: all((r.random() < p) == (c == "x") for c in pattern))(random.Random(s)))


def test_a_lost_R_is_settled_by_asking_where_the_stage_is(make_rig) -> None:
    r = make_rig()
    r.stage.initialise()
    r.stage.position()
    r.fw.faults = FaultPlan(drop_prob=0.5, seed=_pattern_seed("x" + "." * 12))
    r.stage.move_to(500.0, 0.0)
    r.fw.faults = FaultPlan()
    assert r.commands.count(b"G,500,0") == 1            # never resent: it had arrived
    assert r.stage.position() == (500.0, 0.0)
    assert r.transport.retries == 1


def test_a_garbled_R_is_settled_the_same_way(make_rig) -> None:
    r = make_rig()
    r.stage.initialise()
    r.stage.focus_um()
    r.fw.faults = FaultPlan(corrupt_prob=0.5, seed=_pattern_seed("x" + "." * 12))
    r.stage.move_focus_to(10.0)
    r.fw.faults = FaultPlan()
    assert r.commands.count(b"U,100") == 1
    assert r.stage.focus_um() == pytest.approx(10.0)


def test_a_silent_move_is_never_retried_and_is_stopped(make_rig) -> None:
    r = make_rig()
    r.stage.initialise()
    r.fw.faults = FaultPlan(stall_moves=True)
    t0 = r.clock.now()
    with pytest.raises(DeviceTimeout) as info:
        r.stage.move_to(1000.0, 0.0)
    assert r.clock.now() - t0 == pytest.approx(r.stage.move_timeout_s(1000.0), abs=0.05)  # + one $ poll
    assert "stage" in str(info.value)
    assert r.commands.count(b"G,1000,0") == 1 and r.commands[-1] == b"K"
    assert not r.fw.is_moving()


def test_dropped_R_times_out_without_resending_the_move(make_rig) -> None:
    r = make_rig()
    r.stage.initialise()
    r.stage.position()
    r.fw.faults = FaultPlan(drop_prob=1.0)
    with pytest.raises(DeviceTimeout):
        r.stage.move_to(500.0, 0.0)
    assert r.commands.count(b"G,500,0") == 1


def test_travel_is_refused_before_anything_is_sent(make_rig) -> None:
    r = make_rig(travel_um=((-1000.0, 1000.0), (-1000.0, 1000.0)))
    r.stage.initialise()
    before = r.transport.bytes_written
    with pytest.raises(SafetyLimitError, match="travel"):
        r.stage.move_to(2000.0, 0.0)
    with pytest.raises(SafetyLimitError):
        r.stage.move_to(float("nan"), 0.0)
    assert r.transport.bytes_written == before
    with pytest.raises(SafetyLimitError):
        r.stage.move_by(0.0, -1500.0)


def test_set_speed_changes_move_time(rig) -> None:
    rig.stage.initialise()
    assert rig.stage.set_speed(2500.0) == 50
    assert rig.fw.sms == 50
    t0 = rig.clock.now()
    rig.stage.move_to(5000.0, 0.0)
    assert rig.clock.now() - t0 >= move_time_s(5000.0, speed_um_s=2500.0) - 1e-9
    with pytest.raises(ValueError, match="speed"):
        rig.stage.set_speed(1e9)


def test_latency_is_waited_through_the_clock(rig) -> None:
    rig.stage.initialise()
    rig.fw.faults = FaultPlan(latency_s=0.05)
    t0 = rig.clock.now()
    assert rig.stage.position() == (0.0, 0.0)
    assert rig.clock.now() - t0 == pytest.approx(0.05, abs=0.005)


def test_a_vanished_port_is_an_error_not_a_hang(rig) -> None:
    rig.stage.initialise()
    rig.server.disconnect()
    with pytest.raises(DeviceError):
        rig.stage.position()


def test_bad_arguments_are_named(rig) -> None:
    with pytest.raises(ValueError, match="finite"):
        rig.stage.move_by(float("inf"), 0.0)
    with pytest.raises(ValueError, match="resolution_um"):
        PriorStage(rig.transport, resolution_um=0.0)


def test_a_waited_move_after_queued_ones_waits_for_its_own_R(make_rig) -> None:
    r = make_rig(confirm_idle_after_move=False)
    r.stage.initialise()
    r.stage.position()
    r.stage.move_to(1000.0, 0.0, wait=False)
    r.stage.move_to(2000.0, 0.0, wait=False)
    t0 = r.clock.now()
    r.stage.move_to(3000.0, 0.0)
    assert r.clock.now() - t0 >= 3 * move_time_s(1000.0) - 1e-9
    assert r.stage._owed_r == 0 and r.fw.position_um()[0] == pytest.approx(3000.0)


def test_from_config(rig) -> None:
    from rig.config import Range, StageConfig

    config = StageConfig(resolution_um=0.1, speed_percent=50, travel_x_um=Range(-10.0, 10.0))
    stage = PriorStage.from_config(rig.transport, config)
    state = stage.initialise()
    assert state.resolution_um == pytest.approx(0.1) and state.speed_percent == 50 and rig.fw.sms == 50
    with pytest.raises(SafetyLimitError):
        stage.move_to(20.0, 0.0)


# ---------------------------------------------------------------- focus drive (Z)


def test_initialise_finds_the_focus_drive_and_its_unit(rig) -> None:
    state = rig.stage.initialise()
    assert state.has_focus and rig.stage.has_focus and state.focus_resolution_um == pytest.approx(0.1)
    assert b"FOCUS" in rig.commands and b"RES,z" in rig.commands


def test_without_a_focus_drive_has_focus_is_false_and_focus_calls_refuse(make_rig) -> None:
    r = make_rig(ProScanOptions(focus_fitted=False))
    state = r.stage.initialise()
    assert not state.has_focus and state.focus_resolution_um is None
    assert b"RES,z" not in r.commands
    before = r.transport.bytes_written
    with pytest.raises(DeviceError, match="no focus drive"):
        r.stage.move_focus_to(1.0)
    with pytest.raises(DeviceError, match="no focus drive"):
        r.stage.focus_um()
    assert r.transport.bytes_written == before


def test_focus_moves_in_um_on_the_wire_in_tenths_with_U_and_D(rig) -> None:
    rig.stage.initialise()
    t0 = rig.clock.now()
    rig.stage.move_focus_to(3.25)
    # 3.25 µm → 32 units of 0.1 µm (nearest, half to even); the move took its time on the clock
    assert rig.commands[rig.commands.index(b"U,32") - 1] == b"PZ" and rig.commands[-1] == b"$"
    assert rig.commands.count(b"PZ") == 2     # not known yet: read until two agree; the next move starts
    #                                           from the known position
    assert rig.clock.now() - t0 >= 2 * (3.2 / 3000.0) ** 0.5 - 1e-9
    assert rig.stage.focus_um() == pytest.approx(3.2) and rig.fw.focus_um() == pytest.approx(3.2)
    assert not rig.fw.is_moving() and rig.fw.position_um()[2] == pytest.approx(3.2)
    rig.stage.move_focus_to(4.0)
    assert rig.commands.count(b"PZ") == 3 and b"U,8" in rig.commands   # focus_um(): once, it agreed
    rig.stage.move_focus_by(-5.8)
    assert b"D,58" in rig.commands and rig.stage.focus_um() == pytest.approx(-1.8)
    n = len(rig.commands)
    rig.stage.move_focus_to(-1.8)               # already there: nothing moves
    assert all(not c.startswith((b"U", b"D")) for c in rig.commands[n:])


def test_focus_outside_its_safety_range_is_refused_before_it_is_sent(make_rig) -> None:
    from rig.config import RigConfig
    from rig.safety import SafetyLimits

    limits = SafetyLimits.from_config(RigConfig())
    r = make_rig(limits=limits)
    r.stage.initialise()
    before = r.transport.bytes_written
    for z in (250.0, -201.0, float("nan")):
        with pytest.raises(SafetyLimitError, match="focus"):
            r.stage.move_focus_to(z)
    assert r.transport.bytes_written == before
    with pytest.raises(SafetyLimitError, match="focus range"):
        r.stage.move_focus_by(500.0)           # checked from where the focus is
    assert not any(c.startswith((b"U", b"D")) for c in r.commands)
    assert len(limits.refusals) == 3 and "focus" in limits.refusals[0]
    r.stage.move_focus_to(199.0)
    assert r.fw.focus_um() == pytest.approx(199.0)


def test_a_silent_focus_move_is_stopped_and_reported(make_rig) -> None:
    r = make_rig()
    r.stage.initialise()
    r.stage.focus_um()
    r.fw.faults = FaultPlan(drop_prob=1.0)
    with pytest.raises(DeviceTimeout):
        r.stage.move_focus_to(10.0)
    r.fw.faults = FaultPlan()
    assert r.commands.count(b"U,100") == 1 and r.commands[-1] == b"K"   # never resent; stopped
    assert not r.fw.is_moving() and r.stage.focus_um() == pytest.approx(10.0)  # it moved; only its R was lost


def test_a_reading_is_taken_until_two_agree_and_a_flipped_digit_is_outvoted() -> None:
    """Where a lost move's stage rests is read so (campaign 62 0 at ff70b43: `PZ` 10 read as 12 ended the run)."""
    from rig.stage import _agreed

    def reads(*values):
        it = iter(values)
        return lambda: next(it)

    assert _agreed(reads(10, 10)) == 10
    assert _agreed(reads(12, 10, 10)) == 10
    assert _agreed(reads((5, 12), (5, 10), (7, 10))) == (5, 10)     # per axis
