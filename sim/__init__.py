"""The simulated robot world of the closed-loop evaluation (stands in for the robot: it
publishes sensors and consumes the corrected costmap; no service imports it)."""

BENCH_TIMEOUT_S = 90.0
"""Sim seconds a benchmark trial (ablation, calibration) may run, fixed with the calibration
protocol; the slowest successful trial of the recorded ablation took 76 s."""
