"""The simulated policy graph, kept running.

    ros2 launch gnfactor_bringup sim_policy.launch.py [task:=push_buttons] [variation:=1]
        [seed:=100000] [checkpoint:=DIR] [camera_rate:=10.0] [keyframe_budget:=8]
        [realtime:=true] [calibration_file:=/tmp/gnfactor_sim/camera_calibration.yaml]

sim + state_publisher + trajectory + voxelizer + act, as `demo` and `evaluate` run them. The
arguments (defaults above) and the nodes come from gnfactor_bringup.graph ('sim_policy'), as for
`ros2 run gnfactor_bringup graph sim_policy`:
- task: the sim task (`tasks` lists them); variation: the task variation; seed: the layout seed.
- checkpoint: the checkpoint directory ('' = the one gnfactor_policy ships for the task).
- camera_rate: the sim camera rate, Hz.
- keyframe_budget: keyframes per episode (gnfactor_common.contract.KEYFRAME_BUDGET).
- realtime: true: wall-clock pace; false: as fast as the CPU allows, on /clock.
- calibration_file: where the sim writes its camera calibration (the voxelizer and
  state_publisher read it).

Publish an instruction on /gnfactor/instruction to start an episode; RViz:
`rviz2 -d <gnfactor_bringup share>/config/gnfactor.rviz`.
"""

from gnfactor_bringup.launch_adapter import generate


def generate_launch_description():
    return generate('sim_policy')
