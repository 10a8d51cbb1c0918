"""Run inside the lerobot virtualenv (tests/helpers/reader_venvs.py), never with slim-bench imported:
reads a LeRobotDataset export with lerobot's own LeRobotDataset and saves what it decoded.

    python read_lerobot.py ROOT OUT.npz
"""
import json
import sys
from importlib.metadata import version

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

root, out = sys.argv[1], sys.argv[2]
ds = LeRobotDataset("slim-bench/export-check", root=root)
cols = {"action": [], "observation.state": [], "episode_index": [], "frame_index": [], "timestamp": [],
        "next.success": [], "observation.images.workspace": [], "observation.images.wrist": []}
tasks = []
for i in range(len(ds)):
    item = ds[i]
    tasks.append(item["task"])
    for key in cols:
        value = item[key].numpy()
        if key.startswith("observation.images."):
            value = np.round(value.transpose(1, 2, 0) * 255.0).astype(np.uint8)   # (3,H,W) [0,1] -> (H,W,3)
        cols[key].append(value)
np.savez(out, **{k: np.stack(v) for k, v in cols.items()})
print(json.dumps({"lerobot": version("lerobot"), "len": len(ds), "episodes": ds.num_episodes, "fps": ds.fps,
                  "tasks": sorted(set(tasks)), "video_keys": ds.meta.video_keys,
                  "stats_keys": sorted(ds.meta.stats), "episode_lengths": [int(x) for x in ds.meta.episodes["length"]]}))
