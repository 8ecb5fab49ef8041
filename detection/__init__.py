"""2D drone detectors (stands alone: imports nothing else of swarmtrack)."""
