"""Configs, graph start-up, collection and evaluation commands for GNFactor on the xArm."""
