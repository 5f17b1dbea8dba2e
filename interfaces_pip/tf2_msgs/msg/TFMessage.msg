# A batch of transforms, as on /tf and /tf_static (upstream tf2_msgs, jazzy).
geometry_msgs/TransformStamped[] transforms
