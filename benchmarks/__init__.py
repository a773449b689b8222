"""Performance figures: printed (median and spread of repeated runs), never asserted."""
