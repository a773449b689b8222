"""The emulated bench wired together: drivers on ptys, the world reading the devices, one simulated clock."""

from __future__ import annotations

import numpy as np
import pytest

from rig.emulated import open_emulated_rig


def _script(seed: int) -> tuple[list, np.ndarray, dict]:
    """Bring a bench up, move every device, grab frames; return every byte on every port with its time."""
    log: list = []
    with open_emulated_rig(seed) as bench:
        rig = bench.rig
        for transport in rig.transports.values():
            transport.taps.append(lambda port, direction, data, t: log.append((port, direction, data, round(t, 9))))
        rig.initialise()
        rig.stage.move_by(20.0, -10.0)
        rig.injection.move_by({"x": -15.0})
        rig.pump.withdraw(0.05, 5.0)
        rig.holding.position()
        frames = [rig.camera.grab() for _ in range(3)]
        return log, frames[-1].image, bench.truth()


def test_the_same_seed_gives_the_same_bytes_on_every_port_and_the_same_frames() -> None:
    log_a, image_a, truth_a = _script(11)
    log_b, image_b, truth_b = _script(11)
    assert {entry[0] for entry in log_a} == {"stage", "holding", "injection", "pump"}
    assert log_a == log_b
    assert np.array_equal(image_a, image_b)
    assert truth_a == truth_b


def test_the_world_follows_the_injection_manipulator() -> None:
    with open_emulated_rig(5) as bench:
        rig = bench.rig
        rig.initialise()
        before = np.array(bench.world.inputs.injection_tip_um())
        rig.injection.move_by({"x": -25.0, "y": 4.0})
        bench.clock.sleep(0.01)
        after = np.array(bench.world.inputs.injection_tip_um())
        assert after - before == pytest.approx([-25.0, 4.0, 0.0], abs=0.05)


def test_the_oocyte_starts_held_at_the_scenario_suction() -> None:
    with open_emulated_rig(2) as bench:
        bench.rig.initialise()
        bench.clock.sleep(0.5)
        truth = bench.truth()
        assert truth["hold"] == "held" and not truth["damaged"]
        assert truth["suction_pa"] > truth["min_suction_pa"]


def test_the_rig_frame_reads_back_the_tip_the_world_sees_after_a_withdraw() -> None:
    with open_emulated_rig(5) as bench:
        rig = bench.rig
        rig.initialise()
        rig.injection.move_by({"x": -10.0})
        rig.injection.withdraw(30.0)
        bench.clock.sleep(0.01)
        read_back = rig.frames["injection"].to_bench(rig.injection.position())
        assert np.array(read_back) == pytest.approx(bench.world.inputs.injection_tip_um(), abs=0.05)
