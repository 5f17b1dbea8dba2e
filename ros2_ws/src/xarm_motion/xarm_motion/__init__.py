"""Keyframe pose to Pinocchio IK to Ruckig time-optimal joint trajectory for the UFACTORY xArm."""
