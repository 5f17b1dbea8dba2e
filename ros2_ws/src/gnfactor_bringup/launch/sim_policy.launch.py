"""The simulated policy graph, kept running: `ros2 launch gnfactor_bringup sim_policy.launch.py`.

sim + state_publisher + trajectory + voxelizer + act, as `demo` and `evaluate` run them
(gnfactor_bringup.graph, 'sim_policy'). Arguments: task:=push_buttons variation:=1
seed:=100000 checkpoint:=DIR ('' = the checkpoint shipped for the task) realtime:=true|false.
Publish an instruction on /gnfactor/instruction to start an episode; RViz:
`rviz2 -d <gnfactor_bringup share>/config/gnfactor.rviz`.
"""

from gnfactor_bringup.launch_adapter import generate


def generate_launch_description():
    return generate('sim_policy')
