"""VIVE-controller teleoperation of the xArm.

The controller, its mapping to servo targets and keyframe marks, and its calibration (the
recorder is gnfactor_episodes).
"""
