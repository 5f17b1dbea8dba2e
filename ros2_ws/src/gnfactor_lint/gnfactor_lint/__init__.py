"""Checks shared by the workspace packages' tests (no ROS)."""
