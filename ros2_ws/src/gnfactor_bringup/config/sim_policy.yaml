# The simulated policy graph (sim + voxelizer + trajectory + act), layered over each package's
# own parameter file. Scene bounds and grid size are those of the shipped checkpoint's config
# (gnfactor_policy/config/sim50.yaml); the calibration file is the one the sim writes.
sim:
  ros__parameters:
    image_width: 128
    image_height: 128
    focal_length: 110.0
    camera_rate: 10.0
    calibration_file: /tmp/gnfactor_sim/camera_calibration.yaml
voxelizer:
  ros__parameters:
    calibration_files: [/tmp/gnfactor_sim/camera_calibration.yaml]
    scene_bounds: [0.16, -0.32, -0.02, 0.80, 0.32, 0.62]
    grid_size: 50
act:
  ros__parameters:
    scene_bounds: [0.16, -0.32, -0.02, 0.80, 0.32, 0.62]
    grid_size: 50
    precision: bf16
    num_threads: 1
    keyframe_budget: 8
