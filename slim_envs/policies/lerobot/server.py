"""Serve a LeRobot checkpoint over the benchmark's websocket protocol; runs INSIDE the LeRobot virtualenv.

    python slim_envs/policies/lerobot/server.py CHECKPOINT_DIR --wire .../slim_envs/policies/msgpack_numpy.py [--port 0]

It needs only numpy, msgpack, websockets, torch and lerobot: it is started as a file (its folder on
sys.path gives it ``mapping``), never as part of slim_envs, and it encodes messages with the benchmark's own
msgpack_numpy module, loaded from the path ``--wire`` names, so both sides share one set of encoding rules.

The protocol is the one slim_envs.policies.server speaks (see its docstring): per connection the metadata
map first, then request/reply; a request is an observation (reply ``{"actions": (H, 7) float32,
"server_timing": {"infer_ms": ...}}``) or ``{"__reset__": True, "instruction": ..., "seed": ...}`` (reply
``{"__reset__": True}``); on an exception the traceback goes out as a text frame and the connection closes
with 1011. Connections are served one at a time; a client silent for ``--idle-timeout`` seconds is closed
with 1001. With ``--exit-with-stdin`` the server stops when its standard input closes, so a server started
by ``lerobot:`` never outlives the benchmark process that started it, whatever way that one died.

Once listening it prints one line, ``serving lerobot:CHECKPOINT at ws://HOST:PORT``, which the client reads.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

if __package__:   # imported from the benchmark (its tests)
    from . import mapping
else:   # started as a file in the LeRobot venv, where slim_envs is not installed: its folder is sys.path[0]
    import mapping

logger = logging.getLogger("slim_lerobot_server")

RESET_KEY = "__reset__"
PROTOCOL_VERSION = 1                # the `slim_protocol` our server advertises (slim_envs.policies.server)
MAX_MESSAGE_BYTES = 16 * 2**20      # as slim_envs.policies.remote.MAX_MESSAGE_BYTES
IDLE_TIMEOUT_S = 120.0              # as slim_envs.policies.server.IDLE_TIMEOUT_S
CLOSE_GOING_AWAY, CLOSE_INTERNAL_ERROR = 1001, 1011
READY_LINE = "serving lerobot:{checkpoint} at ws://{host}:{port}"


def load_wire(path: str):
    """The benchmark's msgpack_numpy module, loaded from its file (slim_envs itself is not importable here)."""
    spec = importlib.util.spec_from_file_location("slim_msgpack_numpy", path)
    if spec is None or spec.loader is None or not Path(path).is_file():
        raise SystemExit(f"--wire {path!r} is not a Python file")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class LeRobotChunkPolicy:
    """A LeRobot policy that answers one observation with one action chunk (what the protocol asks for)."""

    def __init__(self, checkpoint: Path, device: str = "cpu", threads: int = 1):
        import torch   # only in the LeRobot venv, when a policy is loaded
        from lerobot.configs.policies import PreTrainedConfig   # the LeRobot venv only
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors   # the LeRobot venv only

        torch.set_num_threads(threads)
        self.torch = torch
        cfg = PreTrainedConfig.from_pretrained(checkpoint)
        cfg.device = device
        if getattr(cfg, "n_obs_steps", 1) != 1:
            raise SystemExit(f"{cfg.type} with n_obs_steps={cfg.n_obs_steps} needs an observation history; "
                             f"this server feeds one observation per chunk (n_obs_steps=1 policies such as act)")
        self.cfg = cfg
        self.policy = get_policy_class(cfg.type).from_pretrained(checkpoint, config=cfg).eval()
        overrides = {"device_processor": {"device": device}}
        self.pre, self.post = make_pre_post_processors(cfg, pretrained_path=str(checkpoint),
                                                       preprocessor_overrides=overrides)
        self.image_keys = list(cfg.image_features)
        self.state_dim = int(cfg.robot_state_feature.shape[0])
        self.n_action_steps = int(getattr(cfg, "n_action_steps", 1))
        self.checkpoint = checkpoint

    def reset(self, instruction: str, seed: int | None = None) -> None:
        self.policy.reset()
        if seed is not None:      # ACT is deterministic at inference; noise-driven policies draw from here
            self.torch.manual_seed(int(seed))

    def act(self, wire: dict[str, Any]):
        torch = self.torch
        frame = mapping.dataset_frame(wire, self.image_keys, self.state_dim)
        batch = {k: torch.from_numpy(v) if not isinstance(v, str) else v for k, v in frame.items()}
        with torch.inference_mode():
            chunk = self.policy.predict_action_chunk(self.pre(batch))
            actions = self.post(chunk)
        return mapping.action_chunk(actions.float().cpu().numpy(), self.n_action_steps)

    def metadata(self) -> dict[str, Any]:
        import importlib.metadata as md   # only for the metadata reply
        shape = self.cfg.input_features[self.image_keys[0]].shape if self.image_keys else None
        return {"name": f"lerobot-{self.cfg.type}", "checkpoint": str(self.checkpoint),
                "lerobot": md.version("lerobot"), "torch": md.version("torch"), "policy_type": self.cfg.type,
                "chunk_size": int(getattr(self.cfg, "chunk_size", self.n_action_steps)),
                "n_action_steps": self.n_action_steps, "image_keys": self.image_keys,
                "image_shape": list(shape) if shape else None,
                "parameters": int(sum(p.numel() for p in self.policy.parameters())),
                "uses_privileged": False}


class Server:
    def __init__(self, policy: LeRobotChunkPolicy, wire, idle_timeout_s: float | None):
        self.policy, self.wire, self.idle_timeout_s = policy, wire, idle_timeout_s
        self.metadata = {"policy": policy.metadata(), "uses_privileged": False, "supports_reset": True,
                         "slim_protocol": PROTOCOL_VERSION}
        self._turn = threading.Lock()   # one client at a time: the policy has per-episode state

    def handle(self, ws) -> None:
        with self._turn:
            try:
                ws.send(self.wire.packb(self.metadata))
                while True:
                    try:
                        frame = ws.recv(timeout=self.idle_timeout_s)
                    except TimeoutError:
                        ws.close(CLOSE_GOING_AWAY, f"idle for {self.idle_timeout_s:g} s")
                        return
                    ws.send(self.wire.packb(self._reply(self.wire.unpackb(frame))))
            except Exception as exc:
                if type(exc).__name__.startswith("ConnectionClosed"):
                    return
                logger.exception("policy failed; sending the traceback to the client")
                try:
                    ws.send(traceback.format_exc())
                    ws.close(CLOSE_INTERNAL_ERROR, "policy server error; traceback in the previous frame")
                except Exception:
                    pass

    def _reply(self, message: Any) -> dict[str, Any]:
        if not isinstance(message, dict):
            raise TypeError(f"expected a map (an observation or a reset), got {type(message).__name__}")
        if message.get(RESET_KEY) is True:
            self.policy.reset(str(message.get("instruction", "")), message.get("seed"))
            return {RESET_KEY: True}
        start = time.perf_counter()
        actions = self.policy.act(message)
        return {"actions": actions, "server_timing": {"infer_ms": 1000 * (time.perf_counter() - start)}}


def _exit_when_stdin_closes(stop) -> None:
    def watch() -> None:
        while sys.stdin.buffer.read(4096):
            pass
        stop()
    threading.Thread(target=watch, name="stdin-watch", daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", type=Path, help="a LeRobot pretrained_model folder (config.json, model.safetensors)")
    parser.add_argument("--wire", required=True, help="path of slim_envs/policies/msgpack_numpy.py")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=0, help="0 picks a free port (printed on the ready line)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    parser.add_argument("--idle-timeout", type=float, default=IDLE_TIMEOUT_S, help="seconds; 0: never")
    parser.add_argument("--exit-with-stdin", action="store_true", help="stop when standard input closes")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s %(message)s")

    from websockets.sync.server import serve   # after argument parsing: --help needs no websockets

    wire = load_wire(args.wire)
    policy = LeRobotChunkPolicy(args.checkpoint, device=args.device, threads=args.threads)
    server = Server(policy, wire, args.idle_timeout or None)
    with serve(server.handle, args.host, args.port, max_size=MAX_MESSAGE_BYTES, compression=None) as ws_server:
        if args.exit_with_stdin:
            _exit_when_stdin_closes(ws_server.shutdown)
        port = ws_server.socket.getsockname()[1]
        print(READY_LINE.format(checkpoint=args.checkpoint, host=args.host, port=port), flush=True)
        print(json.dumps(server.metadata["policy"]), file=sys.stderr, flush=True)
        ws_server.serve_forever()
    return 0


if __name__ == "__main__":
    sys.exit(main())
