"""Indentation controllers behind one interface (orient/control/base.py): LQR, PID and none.

    controller = make_controller("lqr")          # or "pid", "none"; params=Parameters(...)
    controller.reset()                           # at each cycle's start
    d_prime_um = controller.update(expected_increment_rad, measured_increment_rad, dt_s,
                                   contact_indentation_um, torque_coefficient_un_per_um)
"""

from __future__ import annotations

from orient.control.base import ControlDecision, IndentationController
from orient.control.lqr import LqrController, LqrGains, default_gains, lqr_gains
from orient.control.none import NoUpdateController
from orient.control.pid import PidController
from orient.parameters import DEFAULT, Parameters

CONTROLLERS = ("lqr", "pid", "none")


def make_controller(kind: str, params: Parameters = DEFAULT) -> IndentationController:
    """A fresh controller of the named kind, configured from `params`."""
    if kind == "lqr":
        return LqrController.from_parameters(params)
    if kind == "pid":
        return PidController(params.pid, params.limits)
    if kind == "none":
        return NoUpdateController(params.limits)
    raise ValueError(f"controller kind {kind!r} is not one of {', '.join(CONTROLLERS)}")


__all__ = ["CONTROLLERS", "ControlDecision", "IndentationController", "LqrController", "LqrGains",
           "NoUpdateController", "PidController", "default_gains", "lqr_gains", "make_controller"]
