"""Path planning (paper eq. 17 and §V-A): the tip position per step, cycles and moves between them."""
