# gnfactor_perception voxelizer (ros2 run gnfactor_perception voxelizer --ros-args --params-file ...)
/**:
  ros__parameters:
    # Camera namespaces to fuse into one grid (realsense2_camera default: /camera/camera).
    cameras: ['/camera/camera']
    # REQUIRED, one extrinsics YAML per camera (docs/interfaces.md "Camera calibration file");
    # no default on purpose: pass it per deployment, e.g.
    #   -p calibration_files:=[/path/to/camera_extrinsics.yaml]
    # calibration_files: ['/path/to/camera_extrinsics.yaml']
    color_topic: color/image_raw
    depth_topic: aligned_depth_to_color/image_raw
    camera_info_topic: color/camera_info
    output_topic: /gnfactor/voxels
    # [xmin, ymin, zmin, xmax, ymax, zmax] in link_base, metres: a 1 m cube in front of the
    # robot, 1 cm cells. A policy checkpoint records the bounds and grid it was trained with.
    scene_bounds: [0.2, -0.5, 0.0, 1.2, 0.5, 1.0]
    grid_size: 100
    min_depth: 0.1
    max_depth: 3.0
    pair_tolerance: 0.01
    sync_tolerance: 0.02
    max_rate: 0.0
    input_reliability: best_effort
    queue_depth: 5
    max_image_pixels: 4194304   # larger colour/depth images are refused on arrival (RealSense max: 1920x1080)
    diagnostics_period: 1.0
    log_throttle: 5.0
