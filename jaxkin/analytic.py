"""Closed-form inverse kinematics for the course's planar arms (2R, 3R, PR, RPR)."""
