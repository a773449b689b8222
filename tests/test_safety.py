"""Safety limits refuse what breaks them, name the limit, and keep a log of refusals."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rig.config import RigConfig
from rig.errors import SafetyLimitError
from rig.safety import SafetyLimits

LIMITS = SafetyLimits.from_config(RigConfig())


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_indentation_above_the_ceiling_is_always_refused(d_um: float) -> None:
    limits = SafetyLimits.from_config(RigConfig())
    if math.isfinite(d_um) and d_um <= limits.indentation_ceiling_um:
        limits.check_indentation(d_um)
    else:
        with pytest.raises(SafetyLimitError, match="indentation"):
            limits.check_indentation(d_um)
        assert limits.refusals


def test_workspace_names_the_axis_and_the_device() -> None:
    LIMITS.check_position("injection", (100.0, 0.0, 0.0))
    with pytest.raises(SafetyLimitError) as info:
        LIMITS.check_position("injection", (100.0, 0.0, -500.0))
    assert "injection" in str(info.value) and "z = -500.00" in str(info.value)


def test_speed_and_suction() -> None:
    with pytest.raises(SafetyLimitError, match="speed"):
        LIMITS.check_speed("stage", 1e6)
    with pytest.raises(SafetyLimitError, match="suction"):
        LIMITS.check_suction(-5.0)
    LIMITS.check_suction(500.0)
