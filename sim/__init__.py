"""The simulated robot world of the closed-loop evaluation (stands in for the robot: it
publishes sensors and consumes the corrected costmap; no service imports it)."""
