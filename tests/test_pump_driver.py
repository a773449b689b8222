"""NewEraPump against the emulated NE-1000 and holding line, over real ptys on the simulated clock."""

from __future__ import annotations

import math
import random

import pytest

from firmware_emulator.clock import SimClock
from firmware_emulator.holding_line import HoldingLine
from firmware_emulator.ne1000 import NE1000Firmware
from firmware_emulator.pty_port import DeviceServer, FaultPlan
from protocols.newera import PumpStatus
from rig.emulated import connect_emulated_port
from rig.errors import DeviceReportedError, DeviceTimeout, ProtocolError, SafetyLimitError
from rig.pump import FlowSegment, NewEraPump, PumpAlarm, SuctionCalibration

PA_PER_UL, TAU_S = 100.0, 60.0


@pytest.fixture
def bench(tmp_path):
    made = []

    def make(driver_options: dict | None = None, **firmware_options):
        clock = SimClock()
        line = HoldingLine(clock, pa_per_ul=PA_PER_UL, leak_tau_s=TAU_S)
        fw = NE1000Firmware(clock, line=line, **firmware_options)
        server = DeviceServer(f"holding-pump-{len(made)}", fw, link_dir=tmp_path)
        transport = connect_emulated_port(server, clock, name="holding-pump", baudrate=19200)
        made.append((server, transport))
        options = {"diameter_mm": 4.699, "calibration": SuctionCalibration(PA_PER_UL, TAU_S)}
        options.update(driver_options or {})
        return clock, fw, line, server, NewEraPump(transport, **options)

    yield make
    for server, transport in made:
        transport.close()
        server.close()


def test_initialise_acknowledges_the_reset_alarm(bench) -> None:
    clock, fw, line, server, pump = bench()
    version = pump.initialise()
    assert (version.model, version.major, version.minor) == (1000, 3, 928)
    assert fw.diameter_mm == pytest.approx(4.699) and fw.alarm is None
    assert pump.status().status == PumpStatus.STOPPED


def test_withdraw_makes_suction_and_the_estimate_follows_the_line(bench) -> None:
    clock, fw, line, server, pump = bench()
    pump.initialise()
    pump.clear_dispensed()
    pump.withdraw(20.0, rate_ul_min=120.0)  # 2 µL/s for 10 s
    assert pump.status().pumping
    clock.sleep(4.0)
    assert pump.suction_estimate_pa() == pytest.approx(line.suction_pa(), rel=1e-2)
    pump.wait_idle(timeout_s=30.0)
    assert pump.dispensed().withdrawn_ul == pytest.approx(20.0)
    clock.sleep(30.0)  # the leak relaxes the suction; the estimate knows the model
    assert pump.suction_estimate_pa() == pytest.approx(line.suction_pa(), rel=1e-2)
    assert 0 < line.suction_pa() < 20.0 * PA_PER_UL
    pump.infuse(5.0, rate_ul_min=60.0)
    pump.wait_idle()
    assert pump.dispensed().infused_ul == pytest.approx(5.0)
    assert pump.suction_estimate_pa() == pytest.approx(line.suction_pa(), rel=1e-2)


def test_stop_mid_run_closes_the_history(bench) -> None:
    clock, fw, line, server, pump = bench()
    pump.initialise()
    pump.withdraw(0, rate_ul_min=60.0)  # continuous
    clock.sleep(3.0)
    pump.stop()
    assert not pump.status().pumping
    clock.sleep(10.0)
    assert pump.suction_estimate_pa() == pytest.approx(line.suction_pa(), rel=1e-2)
    assert pump.dispensed().withdrawn_ul == pytest.approx(3.0, abs=0.01)
    pump.withdraw(1.0, rate_ul_min=60.0)  # a fresh run after the pause-then-stop
    pump.wait_idle()
    assert pump.dispensed().withdrawn_ul == pytest.approx(4.0, abs=0.01)


def test_device_errors_keep_their_code(bench) -> None:
    clock, fw, line, server, pump = bench()
    pump.initialise()
    with pytest.raises(DeviceReportedError) as err:
        pump.withdraw(5.0, rate_ul_min=5000.0)  # beyond a 4.7 mm syringe's plunger speed
    assert err.value.code == "?OOR" and "range" in err.value.text
    assert not pump.status().pumping


def test_stall_surfaces_as_a_typed_alarm(bench) -> None:
    clock, fw, line, server, pump = bench()
    pump.initialise()
    server.set_faults(FaultPlan(stall_moves=True))
    pump.withdraw(5.0, rate_ul_min=60.0)
    with pytest.raises(PumpAlarm) as err:
        pump.wait_idle()
    assert err.value.code == "A?S" and "stalled" in err.value.text
    assert pump.status().status == PumpStatus.STOPPED  # acknowledged


def test_com_errors_are_resent_once(bench) -> None:
    clock, fw, line, server, pump = bench()
    pump.initialise()
    server.set_faults(FaultPlan(error_replies=1))
    assert pump.dispensed().withdrawn_ul == 0.0
    server.set_faults(FaultPlan(error_replies=2))
    with pytest.raises(DeviceReportedError) as err:
        pump.dispensed()
    assert err.value.code == "?COM"


def test_resynchronises_after_garbage(bench) -> None:
    clock, fw, line, server, pump = bench()
    pump.initialise()
    with fw.lock:
        fw.send(b"\x0200W\x03noise\x03")  # a stale reply and junk
    assert pump.status().status == PumpStatus.STOPPED
    with fw.lock:
        fw.send(b"\xff\xfe")  # junk that lands before the next reply's STX
    assert pump.dispensed().withdrawn_ul == 0.0


def test_safety_limits_refuse_before_the_wire(bench) -> None:
    clock, fw, line, server, pump = bench({"max_rate_ul_min": 200.0, "max_suction_pa": 1000.0})
    pump.initialise()
    before = pump.transport.bytes_written
    with pytest.raises(SafetyLimitError, match="rate"):
        pump.withdraw(1.0, rate_ul_min=500.0)
    with pytest.raises(SafetyLimitError, match="Pa"):
        pump.withdraw(20.0, rate_ul_min=100.0)  # ~2 kPa
    with pytest.raises(SafetyLimitError, match="continuous"):
        pump.withdraw(0.0, rate_ul_min=100.0)
    assert pump.transport.bytes_written == before
    pump.withdraw(5.0, rate_ul_min=100.0)
    pump.wait_idle()


def test_queries_retried_run_checked_not_resent(bench) -> None:
    clock, fw, line, server, pump = bench()
    pump.initialise()
    server.set_faults(FaultPlan(drop_prob=1.0))
    before = pump.transport.bytes_written
    with pytest.raises(DeviceTimeout):
        pump.status()
    assert pump.transport.bytes_written - before == pump.retry.attempts * len(b"\r")
    # STP, DIR, RAT, VOL, VOL, DIS answered; the RUN reply lost; the rest answered
    seed = next(s for s in range(20000)
                if (lambda r: all(r.random() >= 0.5 for _ in range(6)) and r.random() < 0.5
                    and all(r.random() >= 0.5 for _ in range(4)))(random.Random(s)))
    server.set_faults(FaultPlan(drop_prob=0.5, seed=seed))
    before = pump.transport.bytes_written
    pump.withdraw(2.0, rate_ul_min=60.0)
    sent = pump.transport.bytes_written - before
    assert sent == len(b"STP\rDIRWDR\rRAT60UM\rVOLUL\rVOL2\rDIS\rRUN\r\r")  # RUN once, then a status poll
    server.set_faults(FaultPlan())
    assert pump.status().pumping  # the one RUN did arrive


def test_addressed_pump(bench) -> None:
    clock, fw, line, server, pump = bench({"address": 7}, address=7)
    pump.initialise()
    pump.withdraw(1.0, rate_ul_min=60.0)
    pump.wait_idle()
    assert pump.dispensed().withdrawn_ul == pytest.approx(1.0)


def test_calibration_closed_form() -> None:
    cal = SuctionCalibration(pa_per_ul=50.0, leak_tau_s=math.inf)
    history = [FlowSegment(0.0, 1.0, 4.0), FlowSegment(10.0, -0.5, 12.0)]
    assert cal.suction_pa(history, 2.0) == pytest.approx(100.0)
    assert cal.suction_pa(history, 20.0) == pytest.approx(150.0)
    assert cal.volume_for_suction_ul(1000.0) == 20.0
    with pytest.raises(ValueError):
        SuctionCalibration(pa_per_ul=0.0)


def test_bad_configuration_and_garbled_data_are_clean_errors(bench) -> None:
    clock, fw, line, server, pump = bench()
    with pytest.raises(ValueError, match="address"):
        NewEraPump(pump.transport, address=100)
    with pytest.raises(ValueError, match="diameter"):
        NewEraPump(pump.transport, diameter_mm=100.0)
    pump.initialise()
    fw.version = "SOMETHING ELSE"  # a reply whose data does not parse, every time: asked 4 times, then an error
    retries = pump.transport.retries
    with pytest.raises(ProtocolError, match="NE<model>"):
        pump.initialise()
    assert pump.transport.retries - retries == pump.retry.attempts - 1


def test_a_version_reply_with_a_flipped_bit_inside_its_frame_is_asked_again(bench) -> None:
    """`NE1 00V3.928`: STX, address, prompt and ETX held, the data did not (campaign seed 1, oocyte 4 trial 2)."""
    clock, fw, line, server, pump = bench()
    pump.initialise()
    good = fw.version
    fw.version = "NE1 00V3.928"

    def restore(port, direction, data, t) -> None:
        if direction == "rx" and b"NE1 00" in data:
            fw.version = good         # the next VER is answered whole

    pump.transport.taps.append(restore)
    retries = pump.transport.retries
    assert pump.initialise().text() == good
    assert pump.transport.retries - retries == 1


def test_from_config_with_safety_limits(bench) -> None:
    from rig.config import PumpConfig, RigConfig, SuctionCalibrationConfig
    from rig.safety import SafetyLimits

    clock, fw, line, server, _ = bench()
    limits = SafetyLimits.from_config(RigConfig())  # suction 0..3000 Pa
    config = PumpConfig(suction=SuctionCalibrationConfig(pa_per_ul=PA_PER_UL, leak_tau_s=TAU_S))
    pump = NewEraPump.from_config(_.transport, config, limits=limits)
    pump.initialise()
    assert fw.diameter_mm == pytest.approx(4.61)
    pump.withdraw(0.4, rate_ul_min=6.0)  # ~40 Pa: the scenario's holding suction
    pump.wait_idle()
    assert pump.suction_estimate_pa() == pytest.approx(line.suction_pa(), rel=1e-2)
    assert 35.0 < line.suction_pa() < 40.0
    with pytest.raises(SafetyLimitError, match="suction"):
        pump.withdraw(60.0, rate_ul_min=60.0)  # ~3.8 kPa after the leak
    with pytest.raises(SafetyLimitError, match="suction"):
        pump.infuse(5.0, rate_ul_min=60.0)  # would push the line into over-pressure


def test_stop_clears_the_power_up_alarm_instead_of_failing_on_it(bench) -> None:
    clock, fw, line, server, pump = bench()
    assert fw.alarm is not None                       # a pump just powered up, never initialised
    pump.stop()                                       # the cleanup path: A?R acknowledged, STP sent again
    assert fw.alarm is None and pump.status().status == PumpStatus.STOPPED


def test_an_alarm_raised_mid_run_stops_the_plunger_and_answers_the_next_requests(bench) -> None:
    clock, fw, line, server, pump = bench()
    pump.initialise()
    pump.withdraw(5.0, rate_ul_min=60.0)
    fw.raise_alarm("S", repeats=2)
    for _ in range(2):
        with pytest.raises(PumpAlarm, match="stalled"):
            pump.status()
    assert not pump.status().pumping


def held_line(bench, withdrawn_ul: float):
    """A pump that has withdrawn `withdrawn_ul` into its line, and the run's parameters believing that suction."""
    from dataclasses import replace

    from orient.parameters import Parameters

    clock, fw, line, server, pump = bench()
    pump.initialise()
    pump.withdraw(withdrawn_ul, rate_ul_min=60.0)
    pump.wait_idle(timeout_s=30.0)
    start_pa = line.suction_pa()
    params = Parameters()
    params = replace(params, pipettes=replace(params.pipettes, aspiration_pressure_pa=start_pa))
    return clock, line, pump, params, start_pa


def test_the_suction_control_tops_the_line_up_against_its_leak(bench) -> None:
    """A long run's holding line leaks (campaign 9 3: 33 -> 6 Pa over 230 s, the oocyte drifted off): once the leak
    took `top_up_fraction` of the start's suction, the control withdraws it back; not before, not when off."""
    from orient.mechanics.suction import SuctionControl
    from orient.orchestrator.settings import SuctionSettings

    clock, line, pump, params, start_pa = held_line(bench, 0.3)
    control = SuctionControl(pump, params, SuctionSettings(), clock.now())
    off = SuctionControl(pump, params, SuctionSettings(top_up_fraction=None), clock.now())
    clock.sleep(10.0)                        # tau 60 s: 15 % gone, under the 25 % that calls for a top-up
    assert control.top_up() == 0.0
    clock.sleep(20.0)                        # 39 % gone
    assert off.top_up() == 0.0
    withdrawn_pa = control.top_up()
    assert withdrawn_pa == pytest.approx(start_pa * (1.0 - math.exp(-30.0 / TAU_S)), rel=0.05)
    assert line.suction_pa() == pytest.approx(start_pa, rel=0.05)
    assert control.topped_up_pa == withdrawn_pa


def test_a_stalled_search_eases_the_hold_once_and_never_under_the_floor(bench) -> None:
    """The search's last resort (search.OutOfPlaneSearch.ease_hold): the line's suction lowered by the drop asked,
    whether or not `suction.enabled`, once; never under `floor_factor` times the literature minimum; restored after."""
    from orient.mechanics.suction import SuctionControl, literature_minimum_pa
    from orient.orchestrator.settings import SuctionSettings

    clock, line, pump, params, start_pa = held_line(bench, 0.4)
    control = SuctionControl(pump, params, SuctionSettings(top_up_fraction=None), clock.now())
    assert control.ease(0.0) == 0.0 and control.lower() == 0.0       # nothing asked; the pushes' drop is off
    assert control.ease(16.0) == pytest.approx(16.0)
    assert line.suction_pa() == pytest.approx(start_pa - 16.0, abs=1.0)
    assert control.ease(16.0) == 0.0                                   # once
    control.restore()
    assert line.suction_pa() == pytest.approx(start_pa, abs=1.0)
    floor_pa = SuctionSettings().floor_factor * literature_minimum_pa(params)
    assert control.ease(1000.0) == pytest.approx(control.believed_pa() + control.lowered_by_pa - floor_pa, abs=0.5)
    assert line.suction_pa() == pytest.approx(floor_pa, abs=1.0)


def test_an_alarm_during_start_up_is_acknowledged_and_the_start_up_sent_again(bench) -> None:
    """Campaign 27 8 at ff70b43: a stall alarm (reported once) met `DIA` and ended the run at start-up."""
    clock, fw, line, server, pump = bench()
    stop = pump.stop

    def stop_then_stall() -> None:         # the firmware's own alarm, raised between two start-up steps
        stop()
        if not getattr(stop_then_stall, "done", False):
            stop_then_stall.done = True
            fw.raise_alarm("S", 1)

    pump.stop = stop_then_stall
    pump.initialise()
    assert fw.diameter_mm == pytest.approx(4.699) and fw.alarm is None
    pump.stop = stop
    fw.raise_alarm("S", 5)                 # an alarm that stays (past the first status and one retry): an error
    pump.stop = stop_then_stall
    stop_then_stall.done = True
    with pytest.raises(PumpAlarm):
        pump.initialise()


def test_a_short_run_whose_reply_is_lost_is_not_run_twice(bench) -> None:
    """A top-up of 0.1 µL at 5 µL/min ends in ~1.2 s; its RUN's reply lost, the pump is stopped again by the
    time the driver asks: the counters read before the RUN tell it ran, so it is not sent again (campaign
    4 5 at 75d5d8e withdrew twice, then faulted on the second RUN's lost reply)."""
    clock, fw, line, server, pump = bench()
    pump.initialise()
    pump.clear_dispensed()
    # STP, DIR, RAT, VOL, VOL, DIS answered; the RUN reply lost; everything after answered
    seed = next(s for s in range(20000)
                if (lambda r: all(r.random() >= 0.5 for _ in range(6)) and r.random() < 0.5
                    and all(r.random() >= 0.5 for _ in range(6)))(random.Random(s)))
    server.set_faults(FaultPlan(drop_prob=0.5, seed=seed, latency_s=0.0))
    pump.reply_timeout_s = 2.0           # the run ends before the driver gives the reply up
    before = pump.transport.bytes_written
    pump.withdraw(0.1, rate_ul_min=5.0)
    server.set_faults(FaultPlan())
    sent = pump.transport.bytes_written - before
    assert sent == len(b"STP\rDIRWDR\rRAT5UM\rVOLUL\rVOL0.1\rDIS\rRUN\r\rDIS\r"), sent   # RUN once
    assert pump.dispensed().withdrawn_ul == pytest.approx(0.1)
    assert not pump.status().pumping
    # the driver's own log holds the run from when it was sent, so its estimate follows the line
    assert pump.suction_estimate_pa() == pytest.approx(line.suction_pa(), rel=0.02)
