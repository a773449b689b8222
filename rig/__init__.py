"""Everything between the controller and the wire: drivers, camera backends, rig
configuration, clocks, safety limits, and the recorder and replay stand-ins."""
