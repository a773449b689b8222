"""The paper's models: ellipse geometry (Appendix A), force (eqs. 3–5), contact (eqs. 6, 8), plant (eq. 12)."""
