"""Where a camera policy's image pathway stands: its auxiliary head's object-position error on
the held-out episodes at chosen frames, in cm (frame 0 is before the arm moves: the estimate the
first grasp depends on). The held-out episodes are the last `--val-episodes` of the dataset, as
in training on cycled conditions.

    python benchmarks/camera_aux_localization.py transfer_cube
    python benchmarks/camera_aux_localization.py insertion \
        --checkpoint checkpoints/default/insertion_cameras.pt
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from rtvla.datasets import LeRobotDataset
from rtvla.model.checkpoint import load_checkpoint
from rtvla.model.policy import PrefixInputs
from rtvla.model.prefix import prepare_images
from rtvla.model.tokenizer import ByteTokenizer
from rtvla.training.data import AuxStats, auxiliary_values

POSE = "observation.environment_state"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("task", choices=["transfer_cube", "insertion"])
    p.add_argument("--checkpoint", help="default: runs/train_cameras_TASK/model.pt")
    p.add_argument("--dataset", help="default: data/cameras_TASK")
    p.add_argument("--val-episodes", type=int, default=8)
    p.add_argument("--frames", type=int, nargs="+", default=[0, 100, 200])
    args = p.parse_args()
    torch.set_num_threads(1)
    ckpt = load_checkpoint(args.checkpoint or f"runs/train_cameras_{args.task}/model.pt")
    c = ckpt.model_config
    if not c.aux_dim:
        raise SystemExit("the checkpoint has no auxiliary head (model.aux_dim is 0)")
    model = ckpt.build_model("cpu").train()  # the head runs in training mode only
    ds = LeRobotDataset(args.dataset or f"data/cameras_{args.task}")
    indices = list(ds.episode_indices)
    train, val = indices[: -args.val_episodes], indices[-args.val_episodes :]
    # the head's target statistics, refitted on the training episodes' targets as training
    # made them (no video decoded; checkpoints do not store them)
    target = (ckpt.train_config.get("auxiliary") or {}).get("target", "frame")
    start = target == "episode_start"
    poses = np.concatenate(
        [auxiliary_values(ds.episode(i, keys=[POSE]), [POSE], target) for i in train]
    )
    stats = AuxStats.fit(torch.from_numpy(poses))
    tokenizer = ByteTokenizer(c.prompt_tokens)
    images = [f"observation.images.{cam}" for cam in c.cameras]
    errors: dict[int, list[float]] = {f: [] for f in args.frames}
    for i in val:
        ep = ds.episode(i, keys=["observation.state", POSE, *images])
        ids, mask = tokenizer.encode(str(ep.get("task", "")))
        for f in args.frames:
            inputs = PrefixInputs(
                ckpt.normalizer.state(torch.as_tensor(ep["observation.state"][f : f + 1])),
                torch.as_tensor(ids)[None],
                torch.as_tensor(mask)[None],
                {
                    cam: prepare_images(
                        torch.from_numpy(np.asarray(ep[key][f : f + 1])), c.camera_size(cam)
                    )
                    for cam, key in zip(c.cameras, images, strict=True)
                },
            )
            with torch.no_grad():
                pred = model.encode(inputs).aux[0] * stats.std + stats.mean
            true = torch.as_tensor(ep[POSE][0 if start else f], dtype=torch.float32)
            for o in range(len(true) // 7):  # 7 values per object: position, quaternion
                errors[f].append(
                    100 * float((pred[7 * o : 7 * o + 3] - true[7 * o : 7 * o + 3]).norm())
                )
    for f, e in errors.items():
        print(
            f"{args.task} frame {f}: object position error "
            f"median {np.median(e):.2f} cm, max {max(e):.2f} cm"
        )


if __name__ == "__main__":
    main()
