"""The polar body's angle carried by the zona's turn (orient/orchestrator/pose_filter.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orient.model.geometry import Ellipse
from orient.orchestrator.context import Observation
from orient.orchestrator.pose_filter import CarriedAngle

OFFSET_RAD = math.radians(73.3)     # the polar body's angle less the zona's long axis (a rigid oocyte)


def frame(turn_rad: float, error_rad: float = 0.0, ellipticity: float = 0.12, axis_error_rad: float = 0.0) -> Observation:
    """A frame of an oocyte turned `turn_rad` about the optical axis: its axis and polar body turned alike,
    vision's polar body angle off by `error_rad`, its axis by `axis_error_rad`."""
    a = 60.0
    theta = math.remainder(turn_rad + axis_error_rad, math.pi)
    el = Ellipse(0.0, 0.0, a, a * (1.0 - ellipticity), theta)
    phi = math.remainder(turn_rad + OFFSET_RAD + error_rad, 2 * math.pi)
    return Observation(0.0, el, phi, (a * math.cos(phi), a * math.sin(phi)))


def test_an_error_that_stays_with_a_pose_averages_out_over_the_poses_the_turn_went_through() -> None:
    rng = np.random.default_rng(3)
    c = CarriedAngle()
    turns = np.radians(np.linspace(-60.0, 17.0, 200))
    # vision's error on the polar body drifts with the pose (up to 2°) and is 1.8° at the last ones
    errors = np.radians(1.0 * np.sin(turns * 7.0) + rng.normal(0.0, 0.2, turns.size))
    errors[-8:] = math.radians(1.8)
    for t, e in zip(turns, errors):
        c.add(frame(float(t), float(e), axis_error_rad=math.radians(0.4)), 0.08)
    last = frame(float(turns[-1]), float(errors[-1]), axis_error_rad=math.radians(0.4))
    truth = float(turns[-1]) + OFFSET_RAD
    phi = c.angle_now(last.ellipse.theta_rad, last.orientation_rad, math.radians(3.0), 20)
    assert abs(math.degrees(last.orientation_rad - truth)) == pytest.approx(1.8)     # the direct reading
    assert abs(math.degrees(math.remainder(phi - truth, 2 * math.pi))) < 0.3


def test_readings_of_another_object_are_gated_and_a_round_zona_or_too_few_frames_give_none() -> None:
    c = CarriedAngle()
    for k in range(30):
        c.add(frame(math.radians(k), 0.0), 0.08)
    for k in range(8):                               # a false polar body, 25° off, for a few frames
        c.add(frame(math.radians(30 + k), math.radians(25.0)), 0.08)
    now = frame(math.radians(40.0))
    phi = c.angle_now(now.ellipse.theta_rad, now.orientation_rad, math.radians(3.0), 20)
    assert math.degrees(math.remainder(phi - (math.radians(40.0) + OFFSET_RAD), 2 * math.pi)) == pytest.approx(0.0, abs=1e-9)
    assert c.angle_now(now.ellipse.theta_rad, now.orientation_rad, math.radians(3.0), 40) is None

    round_zona = CarriedAngle()
    for k in range(30):
        round_zona.add(frame(math.radians(k), ellipticity=0.03), 0.08)
    assert round_zona.angle_now(0.0, 0.0, math.radians(3.0), 1) is None


def test_the_axis_s_180_degrees_take_the_branch_of_the_direct_reading_across_the_wrap() -> None:
    c = CarriedAngle()
    for k in range(0, 200, 2):                       # the axis passes ±90° (its angle wraps) on the way
        c.add(frame(math.radians(k - 100.0)), 0.08)
    now = frame(math.radians(100.0))
    phi = c.angle_now(now.ellipse.theta_rad, now.orientation_rad, math.radians(3.0), 20)
    assert math.remainder(phi - now.orientation_rad, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    c.clear()
    assert c.angle_now(now.ellipse.theta_rad, now.orientation_rad, math.radians(3.0), 1) is None
