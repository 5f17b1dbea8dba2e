"""The episode dataset format: rosbag2 (MCAP) demonstration bags and what reads and writes them.

The bags, their recorder, readers, keyframe events and the collection index (index.json of a
`collect` run).
"""
