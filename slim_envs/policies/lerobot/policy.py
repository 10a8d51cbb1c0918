"""``lerobot:CHECKPOINT``: a policy trained with LeRobot, scored by the benchmark through the websocket protocol.

Registered as the ``lerobot`` entry point of group ``slim_envs.policies``. The factory starts
``slim_envs/policies/lerobot/server.py`` with the LeRobot virtualenv's Python as a separate process (its own session,
standard input a pipe so it stops when this process goes away), reads the port it prints, and returns a
RemotePolicy connected to it that maps each observation with slim_envs.policies.lerobot.mapping first. LeRobot and its
torch never load into the benchmark's process, and the benchmark's dependencies stay as they are.

CHECKPOINT is a ``pretrained_model`` folder, a checkpoint folder holding one (``.../checkpoints/005000``), or a
``lerobot-train`` output folder (its ``checkpoints/last``). Options after ``?``: ``python`` (the LeRobot
virtualenv's interpreter; default ``$SLIM_LEROBOT_PYTHON``, else ``$SLIM_LEROBOT_VENV/bin/python``, see
slim_envs.policies.lerobot.venv), ``threads`` (torch CPU threads in the server, default 1), ``device`` (cpu | cuda),
``startup_timeout`` (seconds to wait for the server, default 300), e.g.
``lerobot:runs/act/checkpoints/last?threads=2``.
"""
from __future__ import annotations

import hashlib
import json
import os
import queue
import re
import subprocess
import threading
from pathlib import Path
from typing import Any, Mapping
from urllib.parse import parse_qsl

import numpy as np

from slim_envs.resizing import resize
from slim_envs.policies import msgpack_numpy
from slim_envs.policies.remote import RemotePolicy
from slim_envs.policies.lerobot import mapping
from slim_envs.policies.lerobot.venv import venv_python

SERVER_SCRIPT = Path(__file__).resolve().parent / "server.py"
SPEC_KEYS = ("python", "threads", "device", "startup_timeout")
DEFAULT_STARTUP_TIMEOUT_S = 300.0    # importing lerobot and loading a checkpoint on one busy core takes a minute
READY = re.compile(r"^serving lerobot:.* at (ws://\S+)$")
WEIGHTS_FILE, CONFIG_FILE = "model.safetensors", "config.json"


class LeRobotSpecError(ValueError):
    """A lerobot: spec that names no usable checkpoint or interpreter."""


def resolve_checkpoint(path: str | Path) -> Path:
    """The ``pretrained_model`` folder that ``path`` names (see the module docstring)."""
    path = Path(path).expanduser()
    for candidate in (path, path / "pretrained_model", path / "checkpoints" / "last" / "pretrained_model"):
        if (candidate / CONFIG_FILE).is_file() and (candidate / WEIGHTS_FILE).is_file():
            return candidate.resolve()
    raise LeRobotSpecError(f"{path} holds no LeRobot checkpoint ({CONFIG_FILE} and {WEIGHTS_FILE}, directly, in "
                           f"pretrained_model/ or in checkpoints/last/pretrained_model/)")


def checkpoint_image_size(checkpoint: Path) -> int:
    """The square view size the policy was trained at, from its config's image inputs (all equal in LeRobot)."""
    features = json.loads((checkpoint / CONFIG_FILE).read_text()).get("input_features", {})
    shapes = {tuple(features[key]["shape"]) for key in mapping.VIEW_KEYS.values() if key in features}
    missing = [key for key in mapping.VIEW_KEYS.values() if key not in features]
    if missing or len(shapes) != 1:
        raise LeRobotSpecError(f"{checkpoint / CONFIG_FILE}: the policy must take both views "
                               f"({', '.join(mapping.VIEW_KEYS.values())}) at one size; missing {missing or 'none'}, "
                               f"shapes {sorted(shapes)}")
    channels, height, width = shapes.pop()
    if channels != 3 or height != width:
        raise LeRobotSpecError(f"{checkpoint / CONFIG_FILE}: views must be square RGB, got shape {[channels, height, width]}")
    return int(height)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(2**20), b""):
            digest.update(block)
    return digest.hexdigest()


class ServerProcess:
    """``server.py`` running in the LeRobot virtualenv; ``uri`` once it listens. ``stop`` is idempotent."""

    def __init__(self, python: str, checkpoint: Path, threads: int, device: str, startup_timeout_s: float):
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1",
               "PYTHONPATH": "", "PYTHONNOUSERSITE": "1"}
        cmd = [python, str(SERVER_SCRIPT), str(checkpoint), "--wire", msgpack_numpy.__file__, "--port", "0",
               "--threads", str(threads), "--device", device, "--exit-with-stdin"]
        self._stderr: list[str] = []
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env=env, start_new_session=True, cwd=str(checkpoint))
        lines: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._pump, args=(self.proc.stdout, lines.put), daemon=True).start()
        threading.Thread(target=self._pump, args=(self.proc.stderr, self._keep_stderr), daemon=True).start()
        self.uri = self._wait_ready(lines, startup_timeout_s)

    def _keep_stderr(self, line: str | None) -> None:
        if line is not None:
            self._stderr = (self._stderr + [line])[-40:]   # the tail explains a failed start

    @staticmethod
    def _pump(stream, put) -> None:
        for line in stream:
            put(line.rstrip("\n"))
        put(None)

    def _wait_ready(self, lines: queue.Queue, timeout_s: float) -> str:
        try:
            while True:
                line = lines.get(timeout=timeout_s)
                if line is None:
                    break
                found = READY.match(line)
                if found:
                    return found.group(1)
        except queue.Empty:
            self.stop()
            raise LeRobotSpecError(f"the LeRobot policy server did not start within {timeout_s:g} s") from None
        self.stop()
        raise LeRobotSpecError("the LeRobot policy server exited before serving:\n" + "\n".join(self._stderr[-20:]))

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()           # the server stops itself when its stdin closes
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class LeRobotPolicy(RemotePolicy):
    """RemotePolicy to a LeRobot server this object started and owns (``close`` stops it)."""

    def __init__(self, checkpoint: Path, server: ServerProcess, image_size: int, timeout_s: float = 60.0):
        super().__init__(server.uri, timeout_s=timeout_s)
        self.checkpoint, self.server, self.image_size = checkpoint, server, image_size
        self._weights_sha256 = _sha256(checkpoint / WEIGHTS_FILE)
        self._episode_instruction: str | None = None

    def reset(self, instruction: str, seed: int | None = None) -> None:
        self._episode_instruction = str(instruction)
        super().reset(instruction, seed)

    def act(self, observation: Mapping[str, Any]) -> np.ndarray:
        wire = mapping.wire_observation(observation, self.image_size, self._episode_instruction or "", resize)
        return super().act(wire)

    def metadata(self) -> dict[str, Any]:
        served = dict(self.server_metadata.get("policy", {}))
        return {**served, "name": served.get("name", "lerobot"), "checkpoint": str(self.checkpoint),
                "weights_sha256": self._weights_sha256, "image_size": self.image_size, "uses_privileged": False,
                "adapter": "slim_envs.policies.lerobot (websocket)"}

    def close(self) -> None:
        super().close()
        self.server.stop()


def parse_spec(spec: str) -> tuple[str, dict[str, str]]:
    path, _, query = spec.partition("?")
    if not path:
        raise LeRobotSpecError("lerobot: spec needs a checkpoint folder, e.g. lerobot:runs/act/checkpoints/last")
    options = dict(parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query)))
    unknown = sorted(set(options) - set(SPEC_KEYS))
    if unknown:
        raise LeRobotSpecError(f"unknown lerobot: option {unknown[0]!r}; valid: {', '.join(SPEC_KEYS)}")
    return path, options


def _number(options: dict[str, str], key: str, kind, default):
    try:
        value = kind(options.get(key, default))
    except ValueError:
        raise LeRobotSpecError(f"lerobot: option {key} must be a number, got {options[key]!r}") from None
    if value <= 0:
        raise LeRobotSpecError(f"lerobot: option {key} must be positive, got {value}")
    return value


def policy_from_spec(spec: str, timeout_s: float | None = None) -> LeRobotPolicy:
    """The factory behind ``lerobot:SPEC`` (see the module docstring)."""
    path, options = parse_spec(spec)
    checkpoint = resolve_checkpoint(path)
    image_size = checkpoint_image_size(checkpoint)
    python = options.get("python") or venv_python()
    if not Path(python).is_file():
        raise LeRobotSpecError(f"no LeRobot interpreter at {python}: build the virtualenv with "
                               f"`python -m slim_envs.policies.lerobot.venv` or name one with ?python=PATH")
    threads = _number(options, "threads", int, 1)
    startup = _number(options, "startup_timeout", float, DEFAULT_STARTUP_TIMEOUT_S)
    server = ServerProcess(python, checkpoint, threads, options.get("device", "cpu"), startup)
    try:
        return LeRobotPolicy(checkpoint, server, image_size, timeout_s=timeout_s or 60.0)
    except BaseException:
        server.stop()
        raise
