# Same code path as full.yaml at toy sizes: a CPU forward + backward takes well under a second.
name: tiny
model:
  grid_size: 20
  scene_bounds: [0.2, -0.5, 0.0, 1.2, 0.5, 1.0]
  in_channels: 10
  unet_channels: [4, 8, 8, 16]
  volume_channels: 16
  patch_size: 5
  patch_channels: 16
  proprio_dim: 4
  proprio_channels: 16
  lang_tokens: 77
  token_dim: 32
  num_latents: 16
  latent_dim: 32
  cross_heads: 1
  cross_dim_head: 16
  self_layers: 1
  self_heads: 2
  self_dim_head: 16
  decoder_heads: 1
  decoder_dim_head: 16
  ff_mult: 2
  attn_dropout: 0.0
  up_channels: 8
  up_kernel: 5
  final_channels: 8
  head_hidden: [32, 32]
  rotation_resolution_deg: 5.0
  spatial_softmax_temperature: 0.01
  fast_upsample: true
field:
  enabled: true
  hidden: 32
  blocks: 2
  feature_dim: 8
  pe_freqs: 6
  pe_freq_factor: 1.5
  n_coarse: 16
  n_fine_depth: 8
  n_fine_uniform: 8
  depth_std: 0.02
  near: 0.1
  far: 2.5
  rays_per_step: 64
  chunk_points: 65536
  lambda_recon: 0.01
  lambda_feat: 0.01
language:
  encoder: hash      # a fixed random table keyed by word hashes: tests and smoke runs only
  path: ""
  tokens: 77
  width: 32
teacher:
  kind: none
  path: ""
  image_size: 64
  cache_dir: ""
data:
  episode_length: 25
  target_size: [16, 16]
  demo_augmentation_every: 10
  se3_translation_fraction: 0.125
  se3_yaw_deg: 45.0
  se3_yaw_step_deg: 5.0
  se3_retries: 10
  keyframe_velocity_threshold: 0.1
  keyframe_cooldown: 4
  gripper_open_threshold: 0.425
  finger_range: [0.0, 0.85]
train:
  lr: 0.0005
  weight_decay: 0.000001
  betas: [0.9, 0.999]
  eps: 0.000001
  trust_clip: 10.0
  batch_size: 2
  iterations: 200
  checkpoint_every: 100
  log_every: 10
  image_every: 100
  seed: 0
  bf16: true
  num_workers: 0
  augment: true
  # each task equally often, as the official code (TaskUniformReplayBuffer; docs/model.md)
  sampling: task_uniform
