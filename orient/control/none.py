"""No indentation update: the contact-mechanics d of eq. (6) alone (the paper's Fig. 8 baseline)."""

from __future__ import annotations

from orient.control.base import IndentationController


class NoUpdateController(IndentationController):
    """d' = d, clipped to the limits; the lag is tracked for the record only."""

    name = "none"

    def _law(self, state, lag_rate_rad_s, contact_indentation_um, torque_coefficient_un_per_um) -> float:
        return contact_indentation_um
