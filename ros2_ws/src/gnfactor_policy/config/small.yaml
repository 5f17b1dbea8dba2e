# Candidate for the shipped checkpoint: the paper's code path and 100^3 grid, narrowed for one CPU core.
# The 100^3 layers dominate the cost (each k3 conv there is tens of ms even at 4-8 channels), so the
# full-resolution widths are minimal (UNet conv0 8, volume 4, translation head 8/4) and the capacity
# sits at low resolution (20^3 tokens, 256 x 128 latents). Run it with precision bf16 (oneDNN AMX).
# Latency: docs/performance.md, "Policy node latency".
name: small
model:
  grid_size: 100
  scene_bounds: [0.2, -0.5, 0.0, 1.2, 0.5, 1.0]   # metres, link_base (1 cm cells)
  in_channels: 10
  unet_channels: [8, 16, 32, 32]
  volume_channels: 4
  patch_size: 5
  patch_channels: 64
  proprio_dim: 4
  proprio_channels: 32
  lang_tokens: 77
  token_dim: 96
  num_latents: 256
  latent_dim: 128
  cross_heads: 1
  cross_dim_head: 32
  self_layers: 2
  self_heads: 4
  self_dim_head: 32
  decoder_heads: 1
  decoder_dim_head: 32
  ff_mult: 2
  attn_dropout: 0.1
  up_channels: 8
  up_kernel: 3
  final_channels: 4
  head_hidden: [128, 128]
  rotation_resolution_deg: 5.0
  spatial_softmax_temperature: 0.01
  fast_upsample: true
field:
  enabled: true
  hidden: 128
  blocks: 3
  feature_dim: 512
  pe_freqs: 6
  pe_freq_factor: 1.5
  n_coarse: 64
  n_fine_depth: 32
  n_fine_uniform: 32
  depth_std: 0.01
  near: 0.1
  far: 4.0
  rays_per_step: 256
  chunk_points: 65536
  lambda_recon: 0.01
  lambda_feat: 0.01
language:
  encoder: minilm
  path: ""
  tokens: 77
  width: 384
teacher:
  kind: none          # sd_vae + path: a local diffusers Stable Diffusion v1.x directory
  path: ""
  image_size: 512
  cache_dir: ""
data:
  episode_length: 25
  target_size: [128, 128]   # [width, height]; 80 x 60 for the 640 x 480 robot camera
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
  iterations: 100000
  checkpoint_every: 10000
  log_every: 100
  image_every: 1000
  seed: 0
  bf16: true
  num_workers: 2
  augment: true
  # each task equally often, as the official code (TaskUniformReplayBuffer; docs/model.md)
  sampling: task_uniform
