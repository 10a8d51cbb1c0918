"""``slim-envs demos export DIR --format lerobot``: a LeRobotDataset v3.0 (what lerobot >= 0.4 reads).

    meta/info.json                                   codebase_version "v3.0", fps, features, totals, paths
    meta/tasks.parquet                               task string (the pandas index) -> task_index
    meta/episodes/chunk-000/file-000.parquet         one row per episode: index ranges, file indices,
                                                     video timestamps, tasks, length, stats/<key>/<stat>
    meta/stats.json                                  the same statistics over the whole dataset
    data/chunk-CCC/file-FFF.parquet                  one row per step (the ``features`` below, videos aside)
    videos/observation.images.<view>/chunk-CCC/file-FFF.mp4

Every demo of every task file in DIR becomes one episode, in order (files by name, demos by number), so a
multi-task directory gives one multi-task dataset; the instruction is the episode's task. Episodes are
concatenated in the data and video files, which roll over to the next file at LeRobot's default sizes
(100 MB of data, 200 MB of video; 1000 files per chunk). Row t of an episode holds obs_t and the action
a_t taken from it (the demo file's convention); ``next.reward`` is the score increase a_t caused,
``next.done`` marks the last step and ``next.success`` is true once the task's score has reached 1.
Frames are upright: row 0 is the top of the picture, as in the environment (info.json says so under
``slim_bench.image_orientation``); videos are described in ``slim_envs.demos.export.video``.
"""
from __future__ import annotations

import json
from pathlib import Path

from slim_envs.extras import require

require("export", "demos export --format lerobot", ("pyarrow", "imageio_ffmpeg"))

import numpy as np  # noqa: E402 - after the check above, which names the extra to install
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

from slim_envs.demos.export import lerobot_stats as lstats  # noqa: E402
from slim_envs.demos.export import video  # noqa: E402
from slim_envs.demos.export.source import SourceDemo, SourceFile, iter_demos  # noqa: E402
from slim_envs.registry import register_exporter  # noqa: E402
from slim_envs.spec import ACTION_LAYOUT, CONTROL_HZ, PROPRIO_LAYOUT, component_names  # noqa: E402

CODEBASE_VERSION = "v3.0"
FPS = CONTROL_HZ                 # one row per control step
ROBOT_TYPE = "kinova_jaco"
CHUNKS_SIZE = 1000               # LeRobot's defaults (lerobot.datasets.utils)
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
INFO_PATH, STATS_PATH, TASKS_PATH = "meta/info.json", "meta/stats.json", "meta/tasks.parquet"
STATE_KEY, ACTION_KEY = "observation.state", "action"
VIDEO_KEYS = {"workspace_rgb": "observation.images.workspace", "wrist_rgb": "observation.images.wrist"}
ORIENTATION = "upright: row 0 of every frame is the top of the picture (no flip needed)"
SUCCESS_SCORE = 1.0


def features(image_size: int) -> dict:
    def scalar(dtype):
        return {"dtype": dtype, "shape": [1], "names": None}
    feats = {key: {"dtype": "video", "shape": [image_size, image_size, 3], "names": ["height", "width", "channels"],
                   "info": {**video.encoding_info(image_size, image_size, FPS), "video.orientation": ORIENTATION}}
             for key in VIDEO_KEYS.values()}
    state_names, action_names = component_names(PROPRIO_LAYOUT), component_names(ACTION_LAYOUT)
    feats[STATE_KEY] = {"dtype": "float32", "shape": [len(state_names)], "names": state_names}
    feats[ACTION_KEY] = {"dtype": "float32", "shape": [len(action_names)], "names": action_names}
    feats["next.reward"], feats["next.done"], feats["next.success"] = scalar("float32"), scalar("bool"), scalar("bool")
    for key, dtype in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                       ("index", "int64"), ("task_index", "int64")):
        feats[key] = scalar(dtype)
    return feats


class _Slot:
    """The (chunk, file) a writer is filling; ``advance`` moves on as LeRobot numbers files."""

    def __init__(self):
        self.chunk, self.file = 0, 0

    def advance(self) -> None:
        self.chunk, self.file = (self.chunk + 1, 0) if self.file == CHUNKS_SIZE - 1 else (self.chunk, self.file + 1)

    def fmt(self, template: str, **kw) -> str:
        return template.format(chunk_index=self.chunk, file_index=self.file, **kw)


def _episode_columns(demo: SourceDemo, episode: int, first_index: int, task_index: int) -> dict[str, np.ndarray]:
    t = demo.length
    frame = np.arange(t, dtype=np.int64)
    score = np.cumsum(demo.rewards.astype(np.float64))
    return {
        STATE_KEY: demo.proprio.astype(np.float32), ACTION_KEY: demo.actions.astype(np.float32),
        "next.reward": demo.rewards.astype(np.float32), "next.done": demo.dones.astype(bool),
        "next.success": score >= SUCCESS_SCORE - 1e-6,
        "timestamp": (frame / FPS).astype(np.float32), "frame_index": frame,
        "episode_index": np.full(t, episode, np.int64), "index": first_index + frame,
        "task_index": np.full(t, task_index, np.int64),
    }


def _table(columns: dict[str, np.ndarray], feats: dict):
    arrays, names = [], []
    for key, ft in feats.items():
        if ft["dtype"] == "video":
            continue
        values = columns[key]
        if ft["shape"] == [1]:
            arrays.append(pa.array(values, type=pa.from_numpy_dtype(np.dtype(ft["dtype"]))))
        else:
            flat = pa.array(np.ascontiguousarray(values).reshape(-1), type=pa.float32())
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, ft["shape"][0]))
        names.append(key)
    return pa.Table.from_arrays(arrays, names=names)


def _tasks_table(tasks: dict[str, int]):
    """tasks.parquet as pandas writes a frame indexed by task string (what LeRobot reads with pandas)."""
    pandas_meta = {"index_columns": ["task"], "column_indexes": [],
                   "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                                "numpy_type": "int64", "metadata": None},
                               {"name": "task", "field_name": "task", "pandas_type": "unicode",
                                "numpy_type": "object", "metadata": None}],
                   "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.0"}
    table = pa.table({"task_index": pa.array(list(tasks.values()), pa.int64()), "task": pa.array(list(tasks), pa.string())})
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


class LeRobotWriter:
    def __init__(self, out: Path, image_size: int):
        self.out, self.image_size = Path(out), image_size
        self.feats = features(image_size)
        self.tasks: dict[str, int] = {}
        self.episodes: list[dict] = []
        self.frames = 0
        self._data_slot, self._data_tables, self._data_bytes = _Slot(), [], 0
        self._video_slots = {key: _Slot() for key in VIDEO_KEYS.values()}
        self._writers: dict[str, video.Mp4Writer] = {}
        self._columns: dict[str, list[np.ndarray]] = {k: [] for k, ft in self.feats.items() if ft["dtype"] != "video"}
        self._hist = {key: np.zeros((3, 256), np.int64) for key in VIDEO_KEYS.values()}

    def add(self, demo: SourceDemo) -> None:
        episode = len(self.episodes)
        task_index = self.tasks.setdefault(demo.instruction, len(self.tasks))
        cols = _episode_columns(demo, episode, self.frames, task_index)
        stats = {k: lstats.vector_stats(v) for k, v in cols.items()}
        row = {"episode_index": episode, "tasks": [demo.instruction], "length": demo.length,
               "data/chunk_index": self._data_slot.chunk, "data/file_index": self._data_slot.file,
               "dataset_from_index": self.frames, "dataset_to_index": self.frames + demo.length}
        for view, key in VIDEO_KEYS.items():
            row.update(self._add_video(key, demo.views[view]))
            hist = lstats.channel_histogram(demo.views[view])
            self._hist[key] += hist
            stats[key] = lstats.image_stats(hist, demo.length)
        row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                    "source": demo.source, "condition": demo.condition})
        row.update(lstats.flat_columns({k: stats[k] for k in self.feats if k in stats}))
        self.episodes.append(row)
        for k, v in cols.items():
            self._columns[k].append(v)
        table = _table(cols, self.feats)
        self._data_tables.append(table)
        self._data_bytes += table.nbytes
        self.frames += demo.length
        if self._data_bytes >= DATA_FILES_SIZE_IN_MB * 2 ** 20:
            self._flush_data()

    def _add_video(self, key: str, frames: np.ndarray) -> dict:
        slot = self._video_slots[key]
        writer = self._writers.get(key)
        if writer is None:
            writer = self._writers[key] = video.Mp4Writer(self.out / slot.fmt(VIDEO_PATH, video_key=key),
                                                          self.image_size, self.image_size, FPS)
        start = writer.frames / FPS
        meta = {f"videos/{key}/chunk_index": slot.chunk, f"videos/{key}/file_index": slot.file,
                f"videos/{key}/from_timestamp": start, f"videos/{key}/to_timestamp": start + len(frames) / FPS}
        writer.write(frames)
        if writer.size_bytes() >= VIDEO_FILES_SIZE_IN_MB * 2 ** 20:
            writer.close()
            del self._writers[key]
            slot.advance()
        return meta

    def close_videos(self) -> None:
        """Finish the open video files (and their ffmpeg processes); also what a failed export calls."""
        for writer in self._writers.values():
            writer.close()
        self._writers.clear()

    def _flush_data(self) -> None:
        if not self._data_tables:
            return
        path = self.out / self._data_slot.fmt(DATA_PATH)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.concat_tables(self._data_tables), path)
        self._data_tables, self._data_bytes = [], 0
        self._data_slot.advance()

    def finish(self, files: list[SourceFile]) -> dict:
        self._flush_data()
        self.close_videos()
        meta = self.out / "meta"
        (meta / "episodes/chunk-000").mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(self.episodes), self.out / EPISODES_PATH.format(chunk_index=0, file_index=0))
        pq.write_table(_tasks_table(self.tasks), self.out / TASKS_PATH)
        stats = {k: lstats.vector_stats(np.concatenate(v)) for k, v in self._columns.items()}
        stats.update({key: lstats.image_stats(self._hist[key], self.frames) for key in VIDEO_KEYS.values()})
        (self.out / STATS_PATH).write_text(json.dumps(lstats.as_json({k: stats[k] for k in self.feats}), indent=2))
        info = self.info(files)
        (self.out / INFO_PATH).write_text(json.dumps(info, indent=2))
        return info

    def info(self, files: list[SourceFile]) -> dict:
        first = files[0].env_args
        return {
            "codebase_version": CODEBASE_VERSION, "robot_type": ROBOT_TYPE,
            "total_episodes": len(self.episodes), "total_frames": self.frames, "total_tasks": len(self.tasks),
            "chunks_size": CHUNKS_SIZE, "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
            "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB, "fps": FPS,
            "splits": {"train": f"0:{len(self.episodes)}"},
            "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": self.feats,
            "slim_bench": {
                "image_orientation": ORIENTATION,
                "views": {key: view for view, key in VIDEO_KEYS.items()},
                "state_layout": [list(x) for x in PROPRIO_LAYOUT], "action_layout": [list(x) for x in ACTION_LAYOUT],
                "row_convention": "row t holds obs_t and the action a_t taken from it; next.* describe the "
                                  "step a_t made (next.success: the task's score has reached 1)",
                "control_hz": CONTROL_HZ, "protocol_version": first.get("protocol_version"),
                "package_version": first.get("package_version"), "mujoco_version": first.get("mujoco_version"),
                "source_files": [f.path.name for f in files],
                "source_image_codec": sorted({f.env_args.get("image_storage", {}).get("codec", "gzip") for f in files}),
                "video_encoding": {"encoder": video.ENCODER, "crf": video.CRF, "gop": video.GOP, "b_frames": 0},
            },
        }


@register_exporter("lerobot")
def export(files: list[SourceFile], out: Path, image_size: int | None = None, show_progress: bool = False) -> dict:
    """Write the dataset into ``out`` (an empty directory); returns info.json's contents."""
    size = image_size or files[0].image_size
    writer = LeRobotWriter(out, size)
    try:
        for demo in iter_demos(files, image_size=size, show_progress=show_progress):
            writer.add(demo)
    except BaseException:
        writer.close_videos()
        raise
    return writer.finish(files)
