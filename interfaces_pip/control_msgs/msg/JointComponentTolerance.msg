# JointTolerance for one component of a multi-DOF (planar or floating) joint.
# X/Y/Z_AXIS: that axis; TRANSLATION: Euclidean distance (m, m/s, m/s^2);
# ROTATION: quaternion difference (rad, rad/s, rad/s^2). Z_AXIS needs a floating joint.
uint16 X_AXIS=1
uint16 Y_AXIS=2
uint16 Z_AXIS=3
uint16 TRANSLATION=4
uint16 ROTATION=5

string joint_name
uint16 component
float64 position
float64 velocity
float64 acceleration
