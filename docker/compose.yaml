# GNFactor on the xArm: the two images of docker/Dockerfile as compose profiles (docker/README.md).
#   docker compose -f docker/compose.yaml --profile sim up --build          the main job, simulated
#   docker compose -f docker/compose.yaml --profile robot run --rm robot    the real xArm + RealSense
# Paths below are relative to this file's folder (docker/).
name: gnfactor

services:
  # The whole simulated graph, headless (sim, state_publisher, voxelizer, act, trajectory, each
  # its own process), running the main job; the GIF and results land in ../out.
  sim:
    profiles: [sim]
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: sim
      args:
        USER_UID: ${HOST_UID:-1000}  # the owner of ../out on the host: HOST_UID=$(id -u)
    image: gnfactor:sim
    # The Dockerfile's CMD, written out: the main job, writing into the volume.
    command: [ros2, run, gnfactor_bringup, demo, --out, /out]
    volumes:
      - ../out:/out
    # Fast DDS maps a 64 MiB shared-memory segment per node process (fastdds_large_data.xml):
    # Docker's default /dev/shm of 64 MiB does not hold one graph's.
    shm_size: 1gb
    environment:
      ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
      ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST

  # The real robot: xarm_ros2's ros2_control driver, realsense2_camera, state_publisher,
  # voxelizer, trajectory and act on the GPU. Set ROBOT_IP, CHECKPOINT and INSTRUCTION (a .env
  # file beside this one works too); `run` rather than `up`, so that Enter confirms each keyframe
  # (robot.yaml: confirm: true).
  robot:
    profiles: [robot]
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: robot
      args:
        USER_UID: ${HOST_UID:-1000}
    image: gnfactor:robot
    command:
      - ros2
      - launch
      - gnfactor_bringup
      - robot.launch.py
      - robot_ip:=${ROBOT_IP:-}
      - dof:=${DOF:-6}
      - checkpoint:=/checkpoint
      - instruction:=${INSTRUCTION:-}
      - calibration_file:=/home/ros/.gnfactor/camera_calibration.yaml
    # The xArm controller box (TCP from xarm_api) and DDS peers on the host and the LAN; ipc:
    # host for Fast DDS shared memory with host processes (RViz) and the host's /dev/shm.
    network_mode: host
    ipc: host
    stdin_open: true
    tty: true
    environment:
      - ROS_DOMAIN_ID  # passed through from the host (unset: ROS's default, 0)
      - ROS_AUTOMATIC_DISCOVERY_RANGE
    volumes:
      # The policy checkpoint directory (an absolute path). Unset, the mount fails with
      # "bind source path does not exist: .../CHECKPOINT-is-not-set" instead of an empty folder.
      - type: bind
        source: ${CHECKPOINT:-CHECKPOINT-is-not-set}
        target: /checkpoint
        read_only: true
        bind:
          create_host_path: false
      # The hand-eye calibration (calibrate's output, docs/calibration.md) at the launch file's
      # default place; made by you beforehand (mkdir ~/.gnfactor), so that it is yours, not root's.
      - type: bind
        source: ${HOME}/.gnfactor
        target: /home/ros/.gnfactor
        bind:
          create_host_path: false
      # The RealSense over USB (librealsense's libusb back end). Bind-mounted with a cgroup rule
      # for USB character devices (major 189) rather than a `devices:` entry: a device entry is
      # the node as it was at start, and the camera comes back under a new node after every
      # hardware reset (realsense2_camera's initial_reset). The blunt alternative is
      # `privileged: true` instead of these two. The host needs librealsense's udev rules.
      - /dev/bus/usb:/dev/bus/usb
    device_cgroup_rules:
      - c 189:* rmw
    group_add:
      - plugdev  # librealsense's udev rules give the camera to plugdev
    # act's torch on the GPU (NVIDIA Container Toolkit on the host).
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]
