"""A pybullet xArm6 that looks to the ROS graph like the xArm driver and a RealSense camera, plus the simulated task suite."""
