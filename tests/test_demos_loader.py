"""The training loader: windows equal the stored demo (padding and mask at the end), with DataLoader workers."""
from __future__ import annotations

import cv2
import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

import test_demos_support as sup
from slim_policy.demo_dataset import DemoWindowDataset

H = 16


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    return sup.reference(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="module")
def stored(ref):
    """Each demo's arrays, its JPEG frames decoded here by OpenCV directly (not through the loader's reader)."""
    def frames(ds):
        return np.stack([cv2.imdecode(x, cv2.IMREAD_COLOR)[..., ::-1] for x in ds[()]])   # BGR -> RGB
    with h5py.File(sup.task_file(ref), "r") as f:
        return [{**{k: f[f"data/demo_{i}/{k}"][()] for k in ("actions", "obs/proprio")},
                 **{k: frames(f[f"data/demo_{i}/{k}"]) for k in ("obs/workspace_rgb", "obs/wrist_rgb")}}
                for i in range(sup.PER_TASK)]


def _expected(demo: dict, t: int) -> dict:
    actions = demo["actions"]
    T = len(actions)
    idx = np.minimum(np.arange(t, t + H), T - 1)   # padding repeats the last action
    future = min(t + H, T - 1)
    return {"actions": actions[idx], "action_mask": np.arange(t, t + H) < T, "proprio": demo["obs/proprio"][t],
            "workspace_rgb": demo["obs/workspace_rgb"][t].transpose(2, 0, 1),
            "wrist_rgb": demo["obs/wrist_rgb"][t].transpose(2, 0, 1),
            "future_workspace_rgb": demo["obs/workspace_rgb"][future].transpose(2, 0, 1),
            "future_wrist_rgb": demo["obs/wrist_rgb"][future].transpose(2, 0, 1),
            "future_clamped": t + H > T - 1}


def _assert_sample(sample: dict, demo: dict, t: int) -> None:
    for key, want in _expected(demo, t).items():
        got = sample[key]
        got = got.numpy() if isinstance(got, torch.Tensor) else got
        assert np.array_equal(got, want), (key, t)


def test_windows_match_the_stored_demo_including_the_padded_end(ref, stored):
    ds = DemoWindowDataset(ref, horizon=H)
    lengths = [len(d["actions"]) for d in stored]
    assert len(ds) == sum(lengths)
    last_of_first = lengths[0] - 1
    for index in (0, 1, last_of_first - H, last_of_first - H + 1, last_of_first - 3, last_of_first,
                  last_of_first + 1, len(ds) - 1):
        sample = ds[index]
        d, t = ds.locate(index)
        assert (sample["demo"], sample["t"]) == (d, t)
        _assert_sample(sample, stored[d], t)
        assert sample["instruction"] == "put the carrot in the bowl" and sample["task"] == sup.TASK
        assert sample["workspace_rgb"].dtype == torch.uint8 and sample["actions"].dtype == torch.float32
    end = ds[last_of_first]
    assert end["action_mask"].tolist() == [True] + [False] * (H - 1) and end["future_clamped"]
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_float_images_are_the_uint8_ones_scaled(ref):
    as_uint8 = DemoWindowDataset(ref, horizon=H)[7]
    as_float = DemoWindowDataset(ref, horizon=H, image_dtype="float32")[7]
    assert as_float["wrist_rgb"].dtype == torch.float32
    assert torch.equal(as_float["wrist_rgb"], as_uint8["wrist_rgb"].float() / 255.0)


def test_dataloader_with_two_workers_after_the_parent_read(ref, stored):
    ds = DemoWindowDataset(ref, horizon=H)
    ds[0]   # the parent now holds an open handle: forked workers must not use it
    loader = DataLoader(ds, batch_size=8, shuffle=True, num_workers=2, generator=torch.Generator().manual_seed(0))
    seen = 0
    for batch in loader:
        assert batch["workspace_rgb"].shape == (len(batch["t"]), 3, sup.SIZE, sup.SIZE)
        assert batch["actions"].shape == (len(batch["t"]), H, 7)
        for k in range(len(batch["t"])):
            d, t = int(batch["demo"][k]), int(batch["t"][k])
            _assert_sample({key: v[k] for key, v in batch.items() if key not in ("instruction", "task")}, stored[d], t)
        seen += len(batch["t"])
    assert seen == len(ds)


def test_windows_without_future_views_leave_them_out_and_keep_the_rest(ref, stored):
    full, lean = DemoWindowDataset(ref, horizon=H), DemoWindowDataset(ref, horizon=H, future_views=False)
    a, b = full[9], lean[9]
    assert not any(k.startswith("future_") and k != "future_clamped" for k in b)
    for key in ("workspace_rgb", "wrist_rgb", "actions", "action_mask", "proprio"):
        assert torch.equal(a[key], b[key]), key


def test_frame_cache_gives_the_model_resize_once_per_demo(ref, stored):
    """--frame-cache: views come back at the model's size, within half a grey level of what the model's own
    resize (slim_policy.vision.preprocess) makes of the full-size frames, decoded once per demo and view."""
    from slim_policy.vision import IMAGENET_MEAN, IMAGENET_STD, preprocess

    size = 32
    ds = DemoWindowDataset(ref, horizon=H, channels_first=False, frame_size=size)
    plain = DemoWindowDataset(ref, horizon=H, channels_first=False)
    for index in (0, 5, len(ds) - 1):
        cached, full = ds[index], plain[index]
        d, t = ds.locate(index)
        assert cached["workspace_rgb"].shape == (size, size, 3) and cached["workspace_rgb"].dtype == torch.uint8
        for view in ("workspace_rgb", "wrist_rgb", "future_wrist_rgb"):
            want = preprocess(full[view][None, None], size)[0, 0]                  # (3, S, S) normalised
            mean, std = torch.tensor(IMAGENET_MEAN).view(3, 1, 1), torch.tensor(IMAGENET_STD).view(3, 1, 1)
            want = (want * std + mean) * 255.0                                       # back to grey levels
            got = cached[view].permute(2, 0, 1).float()
            assert (got - want).abs().max() <= 0.5 + 1e-3, (view, index)
        assert np.array_equal(cached["actions"].numpy(), full["actions"].numpy())
    assert len(ds._frames) == 2 * 2                      # two demos touched (first, last), two views each
    first = ds._frames[(0, "wrist_rgb")]
    ds[1]
    assert ds._frames[(0, "wrist_rgb")] is first          # read from RAM, not decoded again
    with pytest.raises(ValueError, match="frame_size"):
        DemoWindowDataset(ref, horizon=H, frame_size=0)
