import os
import socket

import numpy as np
import torch
import torch.multiprocessing as tmp_mp

from gnfactor_policy.checkpoint import load_model
from gnfactor_policy.config import GNFactorConfig
from gnfactor_policy.data import build_cache
from gnfactor_policy.train import perception_voxelizer
from gnfactor_policy.train import latest_checkpoint, train
from synthetic import synthetic_episode


def _setup(tmp_path, iterations=4):
    d = GNFactorConfig.from_yaml("tiny").to_dict()
    d["train"].update(iterations=iterations, checkpoint_every=2, log_every=1, image_every=2, batch_size=2)
    cfg = GNFactorConfig.from_dict(d)
    build_cache([synthetic_episode(seed=0)], str(tmp_path / "cache"), cfg, progress=False)
    return cfg, perception_voxelizer(cfg)


def test_training_writes_checkpoints_images_scalars_and_resumes(tmp_path, caplog):
    cfg, vox = _setup(tmp_path)
    out = tmp_path / "run"
    losses = train(cfg, str(tmp_path / "cache"), str(out), vox, iterations=2, device="cpu", progress=False)
    assert {"trans", "rot", "grip", "coll", "rgb", "total"} <= set(losses) and "feat" not in losses
    assert all(np.isfinite(v) for v in losses.values())
    assert "feature loss is switched off" in caplog.text
    assert latest_checkpoint(out).name == "step_0000002"
    assert {p.name for p in (out / "images").iterdir()} >= {"step_0000002_rgb.png", "step_0000002_feat.png",
                                                           "step_0000002_gt.png", "step_0000002_depth.png"}
    assert any(p.name.startswith("events.out.tfevents") for p in (out / "tb").iterdir())
    train(cfg, str(tmp_path / "cache"), str(out), vox, iterations=4, device="cpu", progress=False)
    assert latest_checkpoint(out).name == "step_0000004"
    model, cfg2, manifest = load_model(latest_checkpoint(out))
    assert manifest["step"] == 4 and cfg2.data.episode_length == 25


def _ddp_worker(rank, world, port, cache, out, cfg_dict):
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    torch.set_num_threads(1)
    cfg = GNFactorConfig.from_dict(cfg_dict)
    train(cfg, cache, out, perception_voxelizer(cfg),
          iterations=2, device="cpu", progress=False)
    torch.distributed.destroy_process_group()


def test_ddp_gloo_two_processes(tmp_path):
    cfg, _ = _setup(tmp_path, iterations=2)
    d = cfg.to_dict()
    d["field"]["enabled"] = False
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tmp_mp.spawn(_ddp_worker, args=(2, port, str(tmp_path / "cache"), str(tmp_path / "ddp"), d), nprocs=2)
    assert latest_checkpoint(tmp_path / "ddp").name == "step_0000002"
