# Overlay of `act` in the simulated policy graph (gnfactor_bringup.graph: evaluate, demo,
# sim_policy.launch.py), after act.yaml. The grid comes from the checkpoint's config.yaml and the
# keyframe budget from the graph's argument, so neither is repeated here.
act:
  ros__parameters:
    # One torch thread: the sim, the voxelizer and act share the CPU; with more threads act's
    # inference steals the sim's core and the episode runs slower, not faster.
    num_threads: 1
