"""VIVE-controller teleoperation of the xArm and the episode recorder that writes rosbag2 demonstrations."""
