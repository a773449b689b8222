"""The simulated bench: the oocyte, the pipettes, the stage and the dish, with hidden truth.

`scenario` draws a complete, seeded description of one oocyte and its start;
`oocyte` holds its geometry and pose; `contact` and `holding` are the true contact and
aspiration laws; `world` integrates them on the simulated clock.
"""
