"""The orchestrator (issue 6): a state machine sequencing plain step functions over (rig, estimator, controller)."""

from .machine import OrientationMachine, run
from .steps import RunContext
from .summary import summarise

__all__ = ["OrientationMachine", "RunContext", "run", "summarise"]
