# Gripper setpoint (upstream control_msgs, jazzy).
float64 position
float64 max_effort
