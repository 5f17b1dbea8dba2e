# `sim` with the 128x128 camera profile (the GNFactor/RLBench input size); pass after sim.yaml.
/**:
  ros__parameters:
    image_width: 128
    image_height: 128
    focal_length: 110.0
