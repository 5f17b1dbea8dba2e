"""RealSense RGB-D topics to GNFactor's voxel observation."""
