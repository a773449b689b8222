"""Path planning (paper eq. 17 and §V-A): the tip position per step, cycles and moves between them."""

from orient.planning.path import (CyclePlan, PlanningError, StepSetpoint, between_cycles_um, choose_start,
                                  next_cycle, setpoint, tip_position_um, usable_range_rad)

__all__ = ["CyclePlan", "PlanningError", "StepSetpoint", "between_cycles_um", "choose_start", "next_cycle",
           "setpoint", "tip_position_um", "usable_range_rad"]
