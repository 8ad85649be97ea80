"""Bench harness (not real-time): the in-process demo, the soak run, the two-process HIL run and the
fault-injection matrix."""
