"""The GNFactor model, its training, and the act node that emits keyframe poses."""
