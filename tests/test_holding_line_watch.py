"""The rig watches the holding line: the pump is polled before injection-manipulator commands
(at most every 0.5 s of bench time), so a lost pump or an alarm that stays ends the run in a
fault naming the pump, with the tip retracted; an alarm that clears while the pump stood
still is noted and the run goes on. Real ptys, the emulated bench, the simulated clock."""

from __future__ import annotations

import pytest

from rig.emulated import open_emulated_rig
from rig.errors import HoldingLineFault


def _jog_until(bench, until_s: float, step_s: float = 0.1) -> list[float]:
    """Small injection moves every `step_s` of bench time until `until_s`; the times moved at."""
    rig = bench.rig
    times, sign = [], 1.0
    while rig.clock.now() < until_s:
        here = rig.injection.position()
        rig.injection.move_to({"x": here["x"] + sign * 2.0})
        sign = -sign
        times.append(rig.clock.now())
        rig.clock.sleep(step_s)
    return times


def test_an_alarm_that_clears_while_the_pump_stands_still_is_noted_and_the_run_goes_on() -> None:
    with open_emulated_rig(3, faults={"pump": {"alarm_at_s": 1.0}}) as bench:
        rig = bench.rig
        rig.initialise()
        _jog_until(bench, 3.0)
        assert rig.gate.tripped is None
        assert len(rig.gate.recovered) == 1 and "A?S" in rig.gate.recovered[0]
        t_noted = float(rig.gate.recovered[0].split("=")[1].split("s")[0])
        assert 1.0 <= t_noted <= 2.0                      # within a second of bench time
        assert 4 <= rig.gate.polls <= 8                    # at most one poll per 0.5 s


@pytest.mark.parametrize("faults", [{"alarm_at_s": 1.0, "alarm_repeats": 3}, {"disconnect_at_s": 1.0},
                                    {"silent_at_s": 1.0}],
                         ids=["alarm-stays", "pump-lost", "pump-silent"])
def test_a_lost_pump_or_an_alarm_that_stays_is_a_fault_naming_the_pump(faults) -> None:
    with open_emulated_rig(3, faults={"pump": faults}) as bench:
        rig = bench.rig
        rig.initialise()
        with pytest.raises(HoldingLineFault, match="pump") as info:
            _jog_until(bench, 5.0)
        assert info.value.port == "pump"
        message = str(info.value)                           # the port and the last exchange said once each
        assert message.startswith("pump: ") and message.count("pump:") == 1
        assert message.count("last exchange") <= 1
        # noticed within a second of bench time; a silent pump within the next poll (0.5 s) and the
        # watch's 6 attempts of 0.2 s each with their back-off (1.51 s)
        assert rig.clock.now() < (3.1 if "silent_at_s" in faults else 2.0)
        here = rig.injection.position()
        rig.injection.move_to({"x": here["x"] + 30.0})    # the retract is not refused afterwards


def test_a_run_whose_pump_is_lost_retracts_and_ends_in_a_fault_naming_the_pump() -> None:
    from orient.orchestrator.api import run_emulated

    summary = run_emulated(1, faults={"pump": {"disconnect_at_s": 2.0}})
    assert not summary["reached"] and "HoldingLineFault" in summary["fault"] and "pump" in summary["fault"]
    assert "retract injection: ok" in summary["fault_cleanup"]
    assert summary["truth"]["final_indentation_um"] == pytest.approx(0.0, abs=1e-9)


def test_a_silent_pump_is_given_up_on_within_a_second_and_the_run_ends_retracted() -> None:
    """The pump stops answering (its port stays): the watch's short reply timeout (0.2 s x 6 attempts)
    names the pump within 1.6 s of the poll, not the port's 6 x 1 s; the tip is retracted, and
    the cleanup's pump stop is still sent, with the watch's timeout."""
    from orient.orchestrator.api import run_emulated

    summary = run_emulated(1, faults={"pump": {"silent_at_s": 2.0}})
    assert not summary["reached"] and "HoldingLineFault" in summary["fault"] and "pump" in summary["fault"]
    assert "no reply" in summary["fault"]
    assert "retract injection: ok" in summary["fault_cleanup"]
    # given up within the next poll and 1.51 s; the cleanup's pump stop asked once with the same short
    # timeout, not the port's 1 s x 6
    assert summary["sim_time_s"] < 5.0
    assert summary["truth"]["final_indentation_um"] == pytest.approx(0.0, abs=1e-9)


def test_the_watch_keeps_a_live_pump_under_the_worst_recoverable_latency() -> None:
    """50 ms on every reply (the recoverable faults' worst) and 3 % dropped: no false alarm."""
    with open_emulated_rig(3, faults={"pump": {"latency_s": 0.05, "drop_prob": 0.03}}) as bench:
        rig = bench.rig
        rig.initialise()
        _jog_until(bench, 20.0, step_s=0.2)
        assert rig.gate.tripped is None and rig.gate.polls >= 30
