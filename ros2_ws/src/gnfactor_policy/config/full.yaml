# GNFactor as in the paper (CoRL 2023, Table 9 / appendix): 100^3 grid, 0.29 M UNet,
# Perceiver IO with 2048 x 512 latents, 6 self-attention layers, neural feature field 170 -> 512 x 5 -> 516.
# Language: the embedded offline MiniLM encoder (384-wide tokens, projected to the policy);
# for the paper's CLIP text tower set language: {encoder: clip, path: <dir>, width: 512}.
name: full
model:
  grid_size: 100
  scene_bounds: [0.2, -0.5, 0.0, 1.2, 0.5, 1.0]   # metres, link_base (1 cm cells)
  in_channels: 10
  unet_channels: [8, 16, 32, 64]
  volume_channels: 128
  patch_size: 5
  patch_channels: 128
  proprio_dim: 4
  proprio_channels: 128
  lang_tokens: 77
  token_dim: 256
  num_latents: 2048
  latent_dim: 512
  cross_heads: 1
  cross_dim_head: 64
  self_layers: 6
  self_heads: 8
  self_dim_head: 64
  decoder_heads: 1
  decoder_dim_head: 64
  ff_mult: 4
  attn_dropout: 0.1
  up_channels: 128
  up_kernel: 5
  final_channels: 128
  head_hidden: [256, 128]
  rotation_resolution_deg: 5.0
  spatial_softmax_temperature: 0.01
  fast_upsample: true
field:
  enabled: true
  hidden: 512
  blocks: 5
  feature_dim: 512
  pe_freqs: 6
  pe_freq_factor: 1.5
  n_coarse: 64
  n_fine_depth: 32
  n_fine_uniform: 32
  depth_std: 0.01
  near: 0.1
  far: 4.0
  rays_per_step: 512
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
