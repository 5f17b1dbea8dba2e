"""The episode dataset format: rosbag2 (MCAP) demonstration bags, their recorder, readers,
keyframe events and the collection index (index.json of a `collect` run).
"""
