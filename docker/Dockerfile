# syntax=docker/dockerfile:1
# GNFactor on the xArm with ROS 2 Jazzy (apt) on Ubuntu 24.04. Two targets (docker/README.md):
#   sim    the whole simulated graph, headless; default command: the main job (`demo`)
#   robot  sim's packages + xarm_ros2 (from source), realsense2_camera and a CUDA torch
# Build from the repository root (the build context):
#   docker build -f docker/Dockerfile --target sim -t gnfactor:sim .
#
# The official ROS image, its tag pinned to Jazzy's ros-base on Ubuntu 24.04 (Python 3.12). A tag
# is re-pushed with every rebuild of the image: for a lab that must rebuild the same image, pin
# the digest as well (ros:jazzy-ros-base-noble@sha256:...; `docker buildx imagetools inspect
# ros:jazzy-ros-base-noble` prints it).

# The package.xml files alone, so that the rosdep layer below is rebuilt when a dependency
# changes, not on every source edit (the copy of identical files hits the layer cache).
FROM ros:jazzy-ros-base-noble AS manifests
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
WORKDIR /src
COPY ros2_ws/src ./
RUN mkdir /manifests && find . -name package.xml -exec cp --parents {} /manifests/ \;

FROM ros:jazzy-ros-base-noble AS base
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ARG DEBIAN_FRONTEND=noninteractive
# rosdep keys that name a Python library requirements.txt pins: those come from pip into the venv
# (install-python-deps.sh), at the pinned versions. The *-pip keys would otherwise make rosdep run
# an unpinned `pip install` into the system Python, which Ubuntu 24.04 refuses (PEP 668); apt's
# python3-opencv and python3-torch would only be shadowed by the venv's, after a large download.
# tests/test_docker.py checks that every python3-* and *-pip key of ros2_ws/src is listed here.
ARG ROSDEP_SKIP_KEYS="python3-numpy python3-scipy python3-yaml python3-pil python3-tqdm \
python3-opencv python3-torch python3-pytest pinocchio python3-pybullet-pip python3-rosbags-pip \
python3-transformers-pip python3-tensorboardX-pip"
COPY --from=manifests /manifests /tmp/manifests
# DL3008 (pin apt versions) is ignored: the ROS apt repository keeps only the newest build of
# each package, so a pinned version stops resolving at the next sync. The base image's digest
# (above) is what pins them. rosdep's apt-get calls go without recommends too (apt.conf.d).
# python3-dev and g++: pybullet 3.2.7 has no wheel for Python 3.12, pip builds it from source.
# hadolint ignore=DL3008
RUN printf 'APT::Install-Recommends "0";\nAPT::Install-Suggests "0";\n' \
        > /etc/apt/apt.conf.d/90-no-recommends \
    && apt-get update \
    && apt-get install -y --no-install-recommends python3-venv python3-dev g++ \
    && rosdep update --rosdistro "$ROS_DISTRO" \
    && rosdep install --from-paths /tmp/manifests --ignore-src -y --rosdistro "$ROS_DISTRO" \
        --skip-keys "$ROSDEP_SKIP_KEYS" \
    && rm -rf /var/lib/apt/lists/* /tmp/manifests
# The user the images run as. USER_UID: match the host user that owns the ./out volume
# (compose.yaml passes HOST_UID); Ubuntu 24.04's own `ubuntu` user holds 1000 and goes.
# The venv sees apt's rclpy and message packages (--system-site-packages); it is put on PATH only
# in the final stages, after xarm_ros2's CMake build, which must find the system python3.
ARG USER_UID=1000
RUN if getent passwd "$USER_UID" >/dev/null; then \
        userdel --remove "$(getent passwd "$USER_UID" | cut -d: -f1)"; \
    fi \
    && useradd --create-home --no-log-init --uid "$USER_UID" --shell /bin/bash ros \
    && install -d -o ros -g ros /out \
    && /usr/bin/python3 -m venv --system-site-packages /opt/venv
COPY requirements.txt docker/install-python-deps.sh /opt/gnfactor/
COPY docker/entrypoint.sh /entrypoint.sh
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONUNBUFFERED=1

# ---------------------------------------------------------------------------------------- sim
FROM base AS sim
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# The CPU build of torch: the sim image runs on machines without a GPU.
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
RUN bash /opt/gnfactor/install-python-deps.sh "$TORCH_INDEX_URL" /opt/gnfactor/requirements.txt
WORKDIR /ws/ros2_ws
COPY ros2_ws/src src
# colcon run by the venv's Python (apt's colcon is visible to it), so the installed executables'
# shebang is the venv's python3 and they import the pinned libraries.
RUN . /opt/ros/jazzy/setup.bash \
    && /opt/venv/bin/python3 -m colcon build --event-handlers console_cohesion- \
    && rm -rf build log
ENV VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH
# The build argument base created the user with (an ARG ends with its stage).
ARG USER_UID=1000
USER ${USER_UID}
WORKDIR /ws
ENTRYPOINT ["/entrypoint.sh"]
# The main job: the shipped policy pushes a named button in the simulation; GIF and results in /out.
CMD ["ros2", "run", "gnfactor_bringup", "demo", "--out", "/out"]

# -------------------------------------------------------------------------------------- robot
FROM base AS robot
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# xarm_ros2's jazzy branch, as its ReadMe installs it. A branch moves: for a reproducible lab
# image set XARM_ROS2_COMMIT (empty: the branch head at build time; /opt/xarm_ws/XARM_ROS2_COMMIT
# records which one was built). Only the driver packages are built: the ros2_control hardware
# interface with the arm's JointTrajectoryController (xarm_controller), xarm_api's gripper
# action, the URDF; the MoveIt, Gazebo and demo packages are ignored (this project plans its
# own trajectories), and with them MoveIt's and Gazebo's dependencies. Without them nothing
# declares the two controllers xarm_controller/config names, so they are installed by name,
# with realsense2_camera for the camera. rviz2 is skipped: RViz runs on the host
# (gnfactor_bringup/config/gnfactor.rviz), the container is headless.
ARG XARM_ROS2_BRANCH=jazzy
ARG XARM_ROS2_COMMIT=""
ARG DEBIAN_FRONTEND=noninteractive
# hadolint ignore=DL3008
RUN git clone --recursive --branch "$XARM_ROS2_BRANCH" \
        https://github.com/xArm-Developer/xarm_ros2 /opt/xarm_ws/src/xarm_ros2 \
    && if [ -n "$XARM_ROS2_COMMIT" ]; then \
        git -C /opt/xarm_ws/src/xarm_ros2 checkout --recurse-submodules "$XARM_ROS2_COMMIT"; \
    fi \
    && git -C /opt/xarm_ws/src/xarm_ros2 rev-parse HEAD > /opt/xarm_ws/XARM_ROS2_COMMIT \
    && for ignored in xarm_gazebo xarm_moveit_config xarm_moveit_servo xarm_planner demo thirdparty; do \
        touch "/opt/xarm_ws/src/xarm_ros2/$ignored/COLCON_IGNORE"; \
    done \
    && apt-get update \
    && apt-get install -y --no-install-recommends \
        ros-jazzy-realsense2-camera \
        ros-jazzy-joint-trajectory-controller \
        ros-jazzy-joint-state-broadcaster \
    && rosdep install --from-paths /opt/xarm_ws/src --ignore-src -y --rosdistro "$ROS_DISTRO" \
        --skip-keys rviz2 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/xarm_ws
RUN . /opt/ros/jazzy/setup.bash \
    && colcon build --cmake-args -DCMAKE_BUILD_TYPE=Release --event-handlers console_cohesion- \
    && rm -rf build log
# A CUDA build of torch for act on the robot PC's GPU: CUDA 13.0, the build PyPI's torch 2.13.0
# is (it depends on nvidia-cuda-runtime 13.0), so the index has it. It needs an NVIDIA driver
# >= 580 (`nvidia-smi` shows it); for an older driver build with another index, e.g.
# --build-arg TORCH_INDEX_URL=https://download.pytorch.org/whl/cu128 (driver >= 570), if
# PyTorch publishes 2.13.0 for it (pytorch.org, "Previous versions").
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cu130
RUN bash /opt/gnfactor/install-python-deps.sh "$TORCH_INDEX_URL" /opt/gnfactor/requirements.txt
WORKDIR /ws/ros2_ws
COPY ros2_ws/src src
RUN . /opt/ros/jazzy/setup.bash \
    && /opt/venv/bin/python3 -m colcon build --event-handlers console_cohesion- \
    && rm -rf build log
ENV VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH
# The build argument base created the user with (an ARG ends with its stage).
ARG USER_UID=1000
USER ${USER_UID}
WORKDIR /ws
ENTRYPOINT ["/entrypoint.sh"]
# compose.yaml gives the real command (robot.launch.py with its arguments); alone, list them.
CMD ["ros2", "launch", "gnfactor_bringup", "robot.launch.py", "--show-args"]
