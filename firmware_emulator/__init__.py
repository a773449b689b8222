"""The far side of the wire: emulated device firmware behind ptys, the simulated bench and its camera.

Knows only the wire: it never imports `rig` or `orient`.
"""
