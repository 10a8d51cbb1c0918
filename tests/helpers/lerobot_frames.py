"""Runs in the LeRobot virtualenv (tests/test_lerobot_policy.py): what LeRobot itself gives for some frames.

    python lerobot_frames.py DATASET_ROOT OUT.npz INDEX [INDEX ...] [--checkpoint PRETRAINED_MODEL]

For each dataset index: LeRobotDataset's frame (both views as float (3, N, N), the state, the task), and with
--checkpoint the actions LeRobot's own rollout executes from that frame after a reset: ``n_action_steps``
calls of ``select_action`` on the preprocessed frame, each postprocessed (what lerobot-eval does).
Prints one JSON line (the tasks, n_action_steps).
"""
from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.policies.factory import get_policy_class, make_pre_post_processors

VIEWS = ("observation.images.workspace", "observation.images.wrist")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("root")
    parser.add_argument("out")
    parser.add_argument("indices", type=int, nargs="+")
    parser.add_argument("--checkpoint")
    args = parser.parse_args()
    torch.set_num_threads(1)
    ds = LeRobotDataset("slim-bench/test", root=args.root)
    policy = pre = post = None
    if args.checkpoint:
        cfg = PreTrainedConfig.from_pretrained(args.checkpoint)
        cfg.device = "cpu"
        policy = get_policy_class(cfg.type).from_pretrained(args.checkpoint, config=cfg).eval()
        pre, post = make_pre_post_processors(cfg, pretrained_path=args.checkpoint,
                                             preprocessor_overrides={"device_processor": {"device": "cpu"}})
    out, tasks = {}, []
    for i in args.indices:
        item = ds[i]
        for key in VIEWS:
            out[f"{i}/{key}"] = item[key].numpy()
        out[f"{i}/observation.state"] = item["observation.state"].numpy()
        tasks.append(item["task"])
        if policy is not None:
            frame = {k: item[k] for k in (*VIEWS, "observation.state", "task")}
            policy.reset()
            with torch.inference_mode():
                batch = pre(frame)
                actions = [post(policy.select_action(batch)).numpy()[0] for _ in range(policy.config.n_action_steps)]
            out[f"{i}/actions"] = np.stack(actions)
    np.savez(args.out, **out)
    print(json.dumps({"tasks": tasks, "n_action_steps": policy.config.n_action_steps if policy else None}))


if __name__ == "__main__":
    main()
