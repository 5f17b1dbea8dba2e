"""A pybullet xArm6 that looks to the ROS graph like the xArm driver and a RealSense camera.

Plus the simulated task suite.
"""
