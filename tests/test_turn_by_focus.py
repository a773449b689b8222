"""The exploratory turn-by-focus check's geometry (orient/orchestrator/turn_by_focus.py): off by default, the
planes it looks at, the height a planned turn predicts."""

import math

from orient.orchestrator.context import RunContext
from orient.orchestrator.turn_by_focus import CHECK_MAX_PLANES, CHECK_STEP_UM, PolarBodyXZ, check_planes

INF = (float("-inf"), float("inf"))


def test_off_by_default() -> None:
    assert RunContext.__dataclass_fields__["search_turn_by_focus"].default is False


def test_predicted_height_follows_the_turn_sense() -> None:
    pb = PolarBodyXZ(x_um=30.0, z_um=30.0)          # χ = 45°
    pb.planned_rad = -math.radians(45.0)            # −1 turns χ down: to the focal plane
    assert abs(pb.predicted_z_um()) < 1e-9
    pb.planned_rad = math.radians(45.0)             # +1 up: to the top
    assert math.isclose(pb.predicted_z_um(), pb.r_um)


def test_planes_span_last_to_predicted_with_margin() -> None:
    pb = PolarBodyXZ(x_um=40.0, z_um=10.0, planned_rad=math.radians(5.0))
    planes = check_planes(pb, 100.0, INF)
    z1 = pb.predicted_z_um()
    assert planes[0] <= 100.0 + 10.0 - 4.0 + 1e-9 and planes[-1] >= 100.0 + z1 + 4.0 - CHECK_STEP_UM - 1e-9
    assert all(abs(b - a - CHECK_STEP_UM) < 1e-9 for a, b in zip(planes, planes[1:]))


def test_a_wide_span_starts_from_the_last_height() -> None:
    """9 8: last 36 µm, predicted 11.6 µm, found near 34 µm: the capped window keeps the last height."""
    pb = PolarBodyXZ(x_um=24.9, z_um=36.0, planned_rad=-math.radians(40.0))
    planes = check_planes(pb, 0.0, INF)
    assert len(planes) <= CHECK_MAX_PLANES
    assert max(planes) >= 36.0 and min(planes) > pb.predicted_z_um()


def test_planes_keep_to_the_focus_limit_and_skip_the_working_plane() -> None:
    pb = PolarBodyXZ(x_um=10.0, z_um=2.0)
    planes = check_planes(pb, 0.0, (-3.0, 3.0))
    assert all(-3.0 <= z <= 3.0 and z != 0.0 for z in planes)
