# How far position, velocity and acceleration may stray from the setpoints.
# 0: unspecified (keep the default); -1: erased (no limit).
string name
float64 position      # rad or m
float64 velocity      # rad/s or m/s
float64 acceleration  # rad/s^2 or m/s^2
