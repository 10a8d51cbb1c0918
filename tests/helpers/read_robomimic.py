"""Run inside the robomimic virtualenv (tests/helpers/reader_venvs.py), never with slim-bench imported:
reads a robomimic export with robomimic 0.3's SequenceDataset and saves a few samples.

    python read_robomimic.py FILE.hdf5 OUT.npz
"""
import json
import sys
from importlib.metadata import version

import numpy as np
import robomimic.utils.obs_utils as ObsUtils
from robomimic.utils.dataset import SequenceDataset

path, out = sys.argv[1], sys.argv[2]
ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": ["proprio"], "rgb": ["workspace_rgb", "wrist_rgb"]}})
report, saved = {"robomimic": version("robomimic")}, {}
for split in ("train", "valid"):
    ds = SequenceDataset(hdf5_path=path, obs_keys=("workspace_rgb", "wrist_rgb", "proprio"),
                         dataset_keys=("actions", "rewards", "dones"), seq_length=10, frame_stack=1,
                         pad_seq_length=True, hdf5_cache_mode="low_dim", filter_by_attribute=split)
    first = ds[0]
    # What training feeds the network: robomimic's own processing (uint8 HWC -> float CHW in [0, 1]).
    obs, next_obs = ObsUtils.process_obs_dict(first["obs"]), ObsUtils.process_obs_dict(first["next_obs"])
    report[split] = {"demos": list(ds.demos), "len": len(ds)}
    saved[f"{split}_actions"] = first["actions"]
    saved[f"{split}_proprio"] = obs["proprio"]
    saved[f"{split}_wrist"] = obs["wrist_rgb"]                 # (10, 3, H, W) float in [0, 1]
    saved[f"{split}_next_wrist"] = next_obs["wrist_rgb"]
np.savez(out, **saved)
print(json.dumps(report))
