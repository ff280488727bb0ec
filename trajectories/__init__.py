"""Jerk-limited pose trajectories (Ruckig): pure planning, no I/O, no clock."""
