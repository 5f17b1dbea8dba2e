"""`ros2 run gnfactor_bringup motion_tour`: the sim arm executes a fixed keyframe tour, headless.

Starts `sim` and `trajectory` as their own processes (their installed parameter files), sends
a fixed tour of keyframes through the motion node, prints each outcome and the TCP error
measured in the sim, writes a GIF of the camera stream, and stops every process on exit.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .keyframe_client import KeyframeClient, KeyframeGoal
from .process_graph import NodeProcess, ProcessGraph, share_path

DOWN = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0]))
# (position m, extra rotation about tool z deg, gripper_open, ignore_collisions, what)
TOUR = [
    ((0.45, 0.15, 0.20), 0, 1, 1, 'above the left of the table'),
    ((0.45, 0.15, 0.05), 0, 1, 0, 'approach straight down along tool z'),
    ((0.45, 0.15, 0.05), 0, 0, 1, 'close the gripper'),
    ((0.40, -0.15, 0.25), 45, 0, 1, 'carry across, turning 45 deg about tool z'),
    ((0.40, -0.15, 0.08), 45, 1, 0, 'approach and open'),
    ((0.35, 0.00, 0.30), 0, 1, 1, 'back to home'),
]


def _parse(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        '--out', default='out/motion_tour', help='folder for the GIF and summary.json'
    )
    parser.add_argument('--timeout', type=float, default=30.0, help='per keyframe, s')
    parser.add_argument('--no-gif', action='store_true', help='do not record the camera')
    return parser.parse_args(argv)


def main(argv=None) -> int:
    """Run the tour; exit code 0 only if every keyframe SUCCEEDED within 5 mm and 2 deg."""
    args = _parse(sys.argv[1:] if argv is None else argv)
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    nodes = [
        NodeProcess(
            'xarm_sim_bridge',
            'sim',
            [
                share_path('xarm_sim_bridge', 'config', 'sim.yaml'),
                share_path('xarm_sim_bridge', 'config', 'sim_128x128.yaml'),
            ],
            {
                'camera_rate': 0.0 if args.no_gif else 10.0,
                'calibration_file': str(out.resolve() / 'camera_calibration.yaml'),
            },
        ),
        NodeProcess(
            'xarm_motion', 'trajectory', [share_path('xarm_motion', 'config', 'trajectory.yaml')]
        ),
    ]
    rclpy.init()
    node = rclpy.create_node('gnfactor_motion_tour')
    client = KeyframeClient(node)
    tcp: list[PoseStamped] = []
    frames: list[np.ndarray] = []
    node.create_subscription(
        PoseStamped, '/sim/tcp_pose', lambda m: tcp.append(m) or (len(tcp) > 10 and tcp.pop(0)), 10
    )
    node.create_subscription(
        Image,
        '/camera/camera/color/image_raw',
        lambda m: frames.append(
            np.frombuffer(bytes(m.data), np.uint8).reshape(m.height, m.width, 3)
        ),
        10,
    )
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    results = []
    with ProcessGraph(nodes, log_dir=out / 'logs') as graph:
        spinner.start()
        deadline = time.monotonic() + 60.0
        while not (client.connected() and tcp) and time.monotonic() < deadline:
            if graph.failed():
                print(f'a node exited during start-up: {graph.failed()} (see {out}/logs)')
                return 1
            time.sleep(0.1)
        if not (client.connected() and tcp):
            print(f'sim or trajectory did not come up within 60 s (see {out}/logs)')
            return 1
        time.sleep(0.5)
        print(
            f'motion tour: {len(TOUR)} keyframes through /gnfactor/keyframe/* -> trajectory -> sim'
        )
        for i, (position, yaw, grip, ignore, what) in enumerate(TOUR):
            rotation = DOWN * Rotation.from_euler('z', yaw, degrees=True)
            t0 = time.monotonic()
            status = client.execute(
                KeyframeGoal(position, rotation.as_quat(), bool(grip), bool(ignore)), args.timeout
            )
            elapsed = time.monotonic() - t0
            time.sleep(0.1)
            p, o = tcp[-1].pose.position, tcp[-1].pose.orientation
            dpos = float(np.linalg.norm(np.array([p.x, p.y, p.z]) - position))
            drot = float(
                np.degrees((Rotation.from_quat([o.x, o.y, o.z, o.w]) * rotation.inv()).magnitude())
            )
            results.append(
                {
                    'keyframe': i,
                    'what': what,
                    'target': list(position),
                    'gripper_open': grip,
                    'ignore_collisions': ignore,
                    'status': status,
                    'seconds': round(elapsed, 2),
                    'tcp_error_mm': round(dpos * 1e3, 2),
                    'tcp_error_deg': round(drot, 3),
                }
            )
            print(
                f'  [{i}] {what:45s} {status:9s} {elapsed:5.2f} s  '
                f'TCP error {dpos * 1e3:5.2f} mm {drot:5.2f} deg'
            )
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    ok = all(
        r['status'] == 'SUCCEEDED' and r['tcp_error_mm'] < 5 and r['tcp_error_deg'] < 2
        for r in results
    ) and len(results) == len(TOUR)
    summary = {'ok': ok, 'keyframes': results}
    if frames and not args.no_gif:
        from PIL import Image as PILImage

        images = [PILImage.fromarray(f) for f in frames[::2]]
        images[0].save(
            out / 'motion_tour.gif', save_all=True, append_images=images[1:], duration=200, loop=0
        )
        summary['gif'] = str(out / 'motion_tour.gif')
        print(f'GIF of the episode ({len(images)} frames): {out / "motion_tour.gif"}')
    (out / 'summary.json').write_text(json.dumps(summary, indent=2))
    print(f'motion tour {"succeeded" if ok else "FAILED"}: summary in {out / "summary.json"}')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
