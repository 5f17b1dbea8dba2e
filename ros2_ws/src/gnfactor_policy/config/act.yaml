# gnfactor_policy act (ros2 run gnfactor_policy act --ros-args --params-file ... -p checkpoint:=DIR)
/**:
  ros__parameters:
    # REQUIRED: a checkpoint directory (model.safetensors, config.yaml, manifest.json); no default
    # on purpose, pass it per deployment: -p checkpoint:=/path/to/checkpoint
    checkpoint: ''
    # Must equal the voxelizer's parameters AND the checkpoint's (start-up refuses a mismatch).
    scene_bounds: [0.2, -0.5, 0.0, 1.2, 0.5, 1.0]
    grid_size: 100
    device: cpu            # cpu, cuda, cuda:N
    precision: auto        # auto (bf16 where native, else fp32), fp32, bf16 (autocast), fp16 (CUDA)
    num_threads: 0         # torch CPU threads (0 = torch default)
    keyframe_budget: 8     # keyframes per episode (gnfactor_common.contract.KEYFRAME_BUDGET)
    top_k: 20              # translation cells drawn on /gnfactor/policy/markers
    translation_refinement: 2   # cells around the argmax averaged for a sub-cell position (0 = cell centre)
    max_joint_state_age: 0.5
    status_timeout: 60.0
    resend_period: 1.0     # no status at all for a keyframe after this: publish it again (same stamp)
    wait_warning: 2.0
    instruction_cache_size: 64   # encoded instructions kept, least recently used dropped (118 KB each with MiniLM: 7.6 MB)
    max_instruction_length: 512  # characters; a longer /gnfactor/instruction is refused (the tokenizer keeps 77 tokens)
    instruction: ''       # start an episode with it at start-up ('' = wait for /gnfactor/instruction)
    # An instruction the checkpoint's card.json does not list: false = warn (log, diagnostics)
    # and act on it; true = refuse it, no motion (needs a checkpoint with a card).
    refuse_unknown_instructions: false
    voxel_topic: /gnfactor/voxels
    warmup: true
    diagnostics_period: 1.0
    log_throttle: 5.0
    debug_inference_delay: 0.0   # TEST ONLY: leave 0
