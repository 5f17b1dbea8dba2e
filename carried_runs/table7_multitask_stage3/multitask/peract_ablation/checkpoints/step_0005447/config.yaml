name: sim50_stage3_peract_ablation
model:
  grid_size: 50
  scene_bounds:
  - 0.16
  - -0.32
  - -0.02
  - 0.8
  - 0.32
  - 0.62
  in_channels: 10
  unet_channels:
  - 8
  - 16
  - 32
  - 32
  volume_channels: 8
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
  final_channels: 8
  head_hidden:
  - 128
  - 128
  rotation_resolution_deg: 5.0
  spatial_softmax_temperature: 0.01
  fast_upsample: true
  proprio_skip: true
  proprio_film: true
  lang_latents: false
  lang_film: false
  lang_match: false
  lang_gate: false
field:
  enabled: false
  hidden: 128
  blocks: 3
  feature_dim: 512
  pe_freqs: 6
  pe_freq_factor: 1.5
  n_coarse: 32
  n_fine_depth: 16
  n_fine_uniform: 16
  depth_std: 0.01
  near: 0.1
  far: 4.0
  rays_per_step: 64
  chunk_points: 65536
  lambda_recon: 0.01
  lambda_feat: 0.01
language:
  encoder: minilm
  path: ''
  tokens: 77
  width: 384
teacher:
  kind: none
  path: ''
  image_size: 512
  cache_dir: ''
data:
  episode_length: 25
  target_size:
  - 128
  - 128
  demo_augmentation_every: 10
  field_views: observation
  se3_translation_fraction: 0.125
  se3_yaw_deg: 15.0
  se3_yaw_step_deg: 5.0
  se3_retries: 10
  keyframe_velocity_threshold: 0.1
  keyframe_cooldown: 4
  gripper_open_threshold: 0.425
  finger_range:
  - 0.0
  - 0.85
train:
  lr: 0.003
  lr_schedule: cosine
  warmup_steps: 200
  lr_min_fraction: 0.05
  weight_decay: 1.0e-06
  betas:
  - 0.9
  - 0.999
  eps: 1.0e-06
  trust_clip: 10.0
  batch_size: 2
  iterations: 10000
  checkpoint_every: 500
  log_every: 50
  image_every: 1000
  seed: 0
  bf16: true
  num_workers: 0
  augment: true
  channels_last: true
  sampling: task_uniform
  task_weights:
    push_buttons: 9
  train_only: []
