"""SiskiyouManipulator against the emulated MC-2000, over real ptys on the simulated clock."""

from __future__ import annotations

import pytest

from firmware_emulator.clock import SimClock
from firmware_emulator.mc2000 import MC2000Firmware
from firmware_emulator.pty_port import DeviceServer, FaultPlan
from rig.emulated import connect_emulated_port
from rig.errors import DeviceReportedError, DeviceTimeout, ProtocolError, SafetyLimitError
from rig.manipulator import SiskiyouManipulator


@pytest.fixture
def bench(tmp_path):
    made = []

    def make(driver_options: dict | None = None, **firmware_options):
        clock = SimClock()
        fw = MC2000Firmware(clock, **firmware_options)
        server = DeviceServer(f"injection-{len(made)}", fw, link_dir=tmp_path)
        transport = connect_emulated_port(server, clock, name="injection", baudrate=38400)
        made.append((server, transport))
        options = {"echo": firmware_options.get("echo", True),
                   "leading_terminator": firmware_options.get("leading_terminator", True)}
        options.update(driver_options or {})
        return clock, fw, server, SiskiyouManipulator(transport, **options)

    yield make
    for server, transport in made:
        transport.close()
        server.close()


def test_initialise_move_and_read_back(bench) -> None:
    clock, fw, server, m = bench()
    m.initialise()
    assert all(m.status(a).enabled for a in "txyz")
    t0 = clock.now()
    m.move_to(x=100.0, y=-50.0, z=25.0)
    assert clock.now() - t0 == pytest.approx(0.62, abs=0.1)  # 100 µm at ~168 µm/s, simulated
    pos = m.position()
    assert pos["x"] == pytest.approx(100.0, abs=0.01) and pos["y"] == pytest.approx(-50.0, abs=0.01)
    assert pos["z"] == pytest.approx(25.0, abs=0.01) and pos["t"] == 0.0
    assert fw.positions_um() == pytest.approx({1: 0.0, 2: 100.0, 3: -50.0, 4: 25.0}, abs=0.01)
    m.move_by(x=-20.0)
    assert m.position()["x"] == pytest.approx(80.0, abs=0.01)
    m.move_to({"t": 300.0})
    m.withdraw(120.0)
    assert m.position()["t"] == pytest.approx(180.0, abs=0.01)
    assert server.errors == []


def test_a_relative_move_reads_pos_once_where_the_axis_is_known_to_rest_twice_otherwise(bench) -> None:
    clock, fw, server, m = bench()
    m.initialise()
    m.move_to(x=100.0)
    sent: list[bytes] = []
    m.transport.taps.append(lambda port, direction, data, t: sent.append(data) if direction == "tx" else None)

    def pos_reads() -> int:
        return sum(data.strip() == b"2 pos" for data in sent)

    m.move_by(x=-20.0)                # x rests at 100 µm (the driver saw the move end): one read
    assert pos_reads() == 1
    m.stop(["x"])                     # an abort: where x rests is no longer known
    sent.clear()
    m.move_by(x=-20.0)
    assert pos_reads() == 2
    assert fw.positions_um()[2] == pytest.approx(60.0, abs=0.01)
    sent.clear()
    assert m.position()["x"] == pytest.approx(60.0, abs=0.01)   # position() reads as a move's start does
    assert pos_reads() == 1
    m.stop(["x"])
    sent.clear()
    m.position()
    assert pos_reads() == 2


@pytest.mark.parametrize("echo,leading", [(True, True), (True, False), (False, True), (False, False)])
def test_framing_switches(bench, echo: bool, leading: bool) -> None:
    clock, fw, server, m = bench(echo=echo, leading_terminator=leading)
    m.initialise()
    m.move_to(y=10.0)
    assert m.position()["y"] == pytest.approx(10.0, abs=0.01)


def test_epics_style_cr_terminator(bench) -> None:
    clock, fw, server, m = bench(driver_options={"terminator": b"\r"})
    m.initialise()
    m.move_to(z=5.0)
    assert fw.position_um(4) == pytest.approx(5.0, abs=0.01)


def test_acknowledgements_mode(bench) -> None:
    clock, fw, server, m = bench(driver_options={"acknowledgements": True})
    m.initialise()
    m.move_to(x=3.0)
    assert m.position()["x"] == pytest.approx(3.0, abs=0.01)


def test_mismatched_echo_switch_is_a_clean_error(bench) -> None:
    clock, fw, server, m = bench(driver_options={"echo": True}, echo=False)
    with pytest.raises((ProtocolError, DeviceTimeout)):
        m.position()


def test_stalled_move_times_out_and_is_aborted(bench) -> None:
    clock, fw, server, m = bench()
    m.initialise()
    server.set_faults(FaultPlan(stall_moves=True))
    t0 = clock.now()
    with pytest.raises(DeviceTimeout, match="aborted"):
        m.move_to(x=50.0, timeout_s=2.0)
    assert clock.now() - t0 == pytest.approx(2.0, abs=0.1)
    assert not fw.is_moving(2)


def test_a_tripped_node_raises_with_its_status(bench) -> None:
    clock, fw, server, m = bench()
    m.initialise()
    server.set_faults(FaultPlan(error_replies=1))
    with pytest.raises(DeviceReportedError) as err:
        m.move_to(x=500.0)
    assert err.value.code == "following error" and err.value.text.startswith("0x")
    m.initialise()  # AB clears the latch, EN re-enables
    m.move_to(x=500.0)
    assert m.position()["x"] == pytest.approx(500.0, abs=0.01)


def test_limit_stop_raises(bench) -> None:
    clock, fw, server, m = bench(hard_limits_counts=(-10_000, 10_000))
    m.initialise()
    with pytest.raises(DeviceReportedError, match="positive limit"):
        m.move_to(x=100.0)  # 19 847 counts, beyond the switch at 10 000
    assert fw.position_um(2) == pytest.approx(10_000 / 198.472)


def test_workspace_and_speed_limits_refuse_before_the_wire(bench) -> None:
    clock, fw, server, m = bench(driver_options={"workspace_um": {"x": (-1000.0, 1000.0)}})
    m.initialise()
    before = m.transport.bytes_written
    with pytest.raises(SafetyLimitError, match="workspace"):
        m.move_to(x=1500.0)
    assert m.transport.bytes_written == before
    with pytest.raises(SafetyLimitError):
        bench(driver_options={"speed_sp": 9000})


def test_resynchronises_after_garbage(bench) -> None:
    clock, fw, server, m = bench()
    m.initialise()
    m.move_to(x=7.0)
    with fw.lock:
        fw.send(b"\x00garbage\r\n\r\n0002 00000001\r\n")  # stale bytes on the line
    assert m.position()["x"] == pytest.approx(7.0, abs=0.01)


def _pattern_seed(pattern: str, p: float = 0.5) -> int:
    """A FaultPlan seed whose first replies are dropped ('x') or pass ('.') as `pattern` says."""
    import random

    return next(s for s in range(200000)
                if (lambda r: all((r.random() < p) == (c == "x") for c in pattern))(random.Random(s)))


def test_queries_are_retried_motion_is_checked_not_resent(bench) -> None:
    clock, fw, server, m = bench()
    m.initialise()
    # The `la` echo passes, the `m` echo is lost, everything after passes.
    server.set_faults(FaultPlan(drop_prob=0.5, seed=_pattern_seed(".x" + "." * 12)))
    m.move_to(x=40.0)
    server.set_faults(FaultPlan())
    assert m.position()["x"] == pytest.approx(40.0, abs=0.01)  # the single `m` did arrive
    assert m.transport.retries == 1
    server.set_faults(FaultPlan(drop_prob=1.0))
    before = m.transport.bytes_written
    with pytest.raises(DeviceTimeout):
        m.status("x")
    assert m.transport.bytes_written - before == m.retry.attempts * len(b"2 st\r\n")  # retried, bounded
    before = m.transport.bytes_written
    with pytest.raises(DeviceTimeout):
        m.move_to(x=41.0)
    assert m.transport.bytes_written - before == m.retry.attempts * len(b"2 la 8137\r\n")  # `la` retried, no `m`


def test_a_lost_m_that_did_not_start_is_sent_once_more(bench) -> None:
    clock, fw, server, m = bench()
    m.initialise()
    before = m.transport.bytes_written
    # the `m` never reaches the node (as if lost on the way): drop what the client writes
    real_receive = fw.receive
    fw.receive = lambda data: None if data.strip().endswith(b" m") and not fw.__dict__.setdefault("_ate", 0) \
        and fw.__dict__.update(_ate=1) is None else real_receive(data)
    m.move_to(x=30.0)
    assert m.position()["x"] == pytest.approx(30.0, abs=0.01)
    assert fw.__dict__.get("_ate") == 1 and m.transport.retries == 1
    assert m.transport.bytes_written > before


def test_from_config_with_safety_limits(bench) -> None:
    from rig.config import ManipulatorConfig, RigConfig
    from rig.safety import SafetyLimits

    clock, fw, server, _ = bench()
    limits = SafetyLimits.from_config(RigConfig())
    checked: list[dict[str, float]] = []
    m = SiskiyouManipulator.from_config(_.transport, ManipulatorConfig(), limits=limits, device="injection",
                                        check_target=checked.append)
    assert m.speed_um_s == pytest.approx(168.0, abs=0.5)  # SP 1000
    m.initialise()
    m.move_to(x=12.0)
    assert checked == [{"x": 12.0}] and fw.position_um(2) == pytest.approx(12.0, abs=0.01)
    with pytest.raises(SafetyLimitError, match="speed"):
        SiskiyouManipulator.from_config(_.transport, ManipulatorConfig(speed=3999), limits=limits)


def test_a_refusing_target_check_stops_the_move_before_the_wire(bench) -> None:
    clock, fw, server, _ = bench()

    def refuse(targets: dict[str, float]) -> None:
        raise SafetyLimitError(f"refused: {targets}", port="injection")

    m = SiskiyouManipulator(_.transport, check_target=refuse)
    m.initialise()
    before = m.transport.bytes_written
    with pytest.raises(SafetyLimitError, match="refused"):
        m.withdraw(50.0)
    # only the position the withdraw starts from: once, as it agrees with where t came to rest at start-up
    assert m.transport.bytes_written - before == len(b"1 pos\r\n")


def _requests(m: SiskiyouManipulator) -> list[bytes]:
    sent: list[bytes] = []
    m.transport.taps.append(lambda port, direction, data, t: sent.append(data) if direction == "tx" else None)
    return sent


def test_a_move_sleeps_through_the_polls_that_could_only_say_moving(bench) -> None:
    clock, fw, server, m = bench()
    m.initialise()
    sent = _requests(m)
    t0 = clock.now()
    m.move_to(x=100.0, y=-50.0)  # ~0.62 s: 31 poll ticks of 20 ms, polled flat out before
    took = clock.now() - t0
    polls = [r for r in sent if r.endswith(b" st\r\n")]
    assert len(polls) <= 4, polls  # each axis once, perhaps once more on the tick after
    assert took == pytest.approx(round(took / m.poll_s) * m.poll_s, abs=1e-9)  # on the poll tick
    assert took - m.expected_move_s(100.0) < m.poll_s + 1e-9
    assert fw.positions_um()[2] == pytest.approx(100.0, abs=0.01)


def test_an_axis_resting_at_its_target_is_left_out_until_it_may_have_moved(bench) -> None:
    clock, fw, server, m = bench()
    m.initialise()
    sent = _requests(m)
    m.move_to(x=10.0, y=0.0, z=0.0)  # y and z rest at 0 since initialise
    assert [r for r in sent if b" la " in r] == [b"2 la 1985\r\n"]
    assert b"2 m\r\n" in sent
    sent.clear()
    m.move_to(x=10.0)  # already there: nothing on the wire
    assert sent == []
    m.stop(["x"])  # an abort forgets where x rests: the next move is sent again
    m.move_to(x=10.0)
    assert b"2 la 1985\r\n" in sent
    m2 = SiskiyouManipulator(m.transport, skip_resting_axes=False)
    m2.initialise()
    sent.clear()
    m2.move_to(x=10.0, y=0.0)
    assert b"3 la 0\r\n" in sent


def test_set_acceleration_shortens_a_short_move_on_every_node(bench) -> None:
    """A 2 µm step hardly reaches SP: its time is mostly the acceleration's, ~2√(d/a), so AC ×4 about halves it."""
    clock, fw, server, m = bench()
    m.initialise()
    t0 = clock.now()
    m.move_to(x=2.0)
    slow_s = clock.now() - t0
    m.set_acceleration(100)
    assert m.accel_ac == 100
    assert {fw.nodes[n].ac for n in m.nodes.values()} == {100}
    assert {fw.nodes[n].dc for n in m.nodes.values()} == {100}
    t0 = clock.now()
    m.move_to(x=4.0)
    fast_s = clock.now() - t0
    assert fast_s == pytest.approx(slow_s / 2, rel=0.25)
    assert m.expected_move_s(2.0) == pytest.approx(fast_s, rel=0.25)   # the driver's timeouts follow
    with pytest.raises(ValueError, match="acceleration AC must be a positive integer"):
        m.set_acceleration(0)
    assert m.accel_ac == 100 and server.errors == []
