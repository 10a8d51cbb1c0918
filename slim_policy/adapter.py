"""SlimPolicy: a trained SLIM checkpoint behind the benchmark's policy interface (slim_envs.policies.base).

Registered as the ``slim`` entry point of group ``slim_envs.policies``: ``slim:SPEC`` on the command line
calls ``policy_from_spec(SPEC)``. SPEC is a checkpoint directory, its model.safetensors or a run directory
(see slim_policy.checkpoint), optionally followed by ``?key=value&...`` with keys
``device`` (cpu | cuda), ``dtype`` (fp32 | bf16), ``seed`` (int: the sampling seed of an episode whose
caller passes none), ``threads`` (int), ``noise_scale``
(float in (0, 1]: the sampling temperature, see slim_policy.sampling.initial_noise), ``flow_steps`` (int:
steps per chunk instead of the checkpoint's ``num_flow_steps``), ``integrator`` (euler | midpoint, see
slim_policy.flow.INTEGRATORS; midpoint makes two velocity calls a step), ``gripper`` (continuous | binary:
binary sends the sign of the predicted closure, fully open or fully closed), ``language_path``
(T5-small dir) and ``lang_cache`` (on-disk embedding cache dir), e.g. ``slim:runs/a?device=cuda&dtype=bf16``.

Each episode is reproducible on its own: ``reset(instruction, seed=)`` reseeds the sampling noise generator
with the episode's seed, which the evaluation runner takes from the protocol (``policy_seed``, the one the
episode record reports), so a trial's actions depend on its seed alone, never on which episodes ran before
it. Without a seed (a caller outside the runner) the spec's ``seed`` is used.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping
from urllib.parse import parse_qsl

import numpy as np
import torch

from slim_envs.policies.base import Policy
from slim_envs.spec import ACTION_DIM, ACTION_LAYOUT, IMAGE_SIZE, PROPRIO_DIM
from slim_policy.checkpoint import load_checkpoint, weights_sha256
from slim_policy.cpu_kernels import describe as describe_cpu_kernels
from slim_policy.flow import INTEGRATORS
from slim_policy.language import LanguageCache, build_encoder
from slim_policy.model import SlimModel
from slim_policy.normalize import NormStats
from slim_policy.sampling import predict_chunk

VIEWS = ("workspace_rgb", "wrist_rgb")   # the order the model was trained on
DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16}
SPEC_KEYS = ("device", "dtype", "seed", "language_path", "lang_cache", "threads", "noise_scale", "flow_steps",
             "integrator", "gripper")
GRIPPER_MODES = ("continuous", "binary")
GRIPPER = next(slice(start, stop) for name, start, stop in ACTION_LAYOUT if name == "gripper")
# Options that are numbers: their type and how an error names it (the rest stay strings).
NUMBER_SPEC_KEYS = {"seed": (int, "an integer"), "threads": (int, "an integer"), "flow_steps": (int, "an integer"),
                    "noise_scale": (float, "a number")}
# CPU inference threads. One call of the tiny preset is a few small matmuls: on the 2-core dev machine it
# took 16.8 ms with 1 torch thread and 163 ms with 2 (OpenMP hand-off costs more than the work), and
# ~1.1 s with two evaluation workers of 2 threads each. Each evaluation worker is its own process.
DEFAULT_CPU_THREADS = 1


def default_device() -> str:
    return "cuda" if torch.cuda.is_available() else "cpu"


def check_device(device: str) -> str:
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but torch sees no CUDA device")
    if device not in ("cpu", "cuda") and not device.startswith("cuda:"):
        raise ValueError(f"unknown device {device!r}; use cpu or cuda")
    return device


def _view(observation: Mapping[str, Any], key: str) -> np.ndarray:
    if key not in observation:
        raise ValueError(f"observation has no {key!r} (keys: {sorted(observation)})")
    img = np.asarray(observation[key])
    if img.shape != (IMAGE_SIZE, IMAGE_SIZE, 3) or img.dtype != np.uint8:
        raise ValueError(f"observation[{key!r}] must be uint8 ({IMAGE_SIZE}, {IMAGE_SIZE}, 3), "
                         f"got {img.dtype} {img.shape}")
    return img


class SlimPolicy(Policy):
    def __init__(self, model: SlimModel, stats: NormStats, language: LanguageCache,
                 device: str = "cpu", seed: int = 0, source: str | None = None, noise_scale: float = 1.0,
                 flow_steps: int | None = None, integrator: str = "euler", gripper: str = "continuous"):
        cfg = model.cfg
        if gripper not in GRIPPER_MODES:
            raise ValueError(f"unknown gripper mode {gripper!r}; valid: {', '.join(GRIPPER_MODES)}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {integrator!r}; valid: {', '.join(INTEGRATORS)}")
        if not (0.0 < noise_scale <= 1.0):       # also refuses NaN
            raise ValueError(f"noise_scale must be in (0, 1], got {noise_scale}")
        if flow_steps is not None and flow_steps < 1:
            raise ValueError(f"flow_steps must be >= 1, got {flow_steps}")
        if cfg.action_dim != ACTION_DIM or cfg.proprio_dim != PROPRIO_DIM or cfg.vision.num_views != len(VIEWS):
            raise ValueError(f"checkpoint expects action_dim {cfg.action_dim}, proprio_dim {cfg.proprio_dim}, "
                             f"{cfg.vision.num_views} views; the benchmark has {ACTION_DIM}, {PROPRIO_DIM}, "
                             f"{len(VIEWS)}")
        if stats.action.dim != ACTION_DIM:
            raise ValueError(f"action normaliser has {stats.action.dim} dims, expected {ACTION_DIM}")
        self.model, self.stats, self.language = model.eval(), stats, language
        self.device, self.seed, self.source, self.noise_scale = device, seed, source, float(noise_scale)
        self.flow_steps, self.integrator = flow_steps or cfg.num_flow_steps, integrator
        self.gripper = gripper
        self.generator = torch.Generator(device=device).manual_seed(seed)
        self._instruction: str | None = None

    @classmethod
    def load(cls, spec: str | Path, device: str | None = None, dtype: str = "fp32", seed: int = 0,
             language_path: str | None = None, lang_cache: str | None = None,
             threads: int = DEFAULT_CPU_THREADS, noise_scale: float = 1.0,
             flow_steps: int | None = None, integrator: str = "euler",
             gripper: str = "continuous") -> "SlimPolicy":
        device = check_device(device or default_device())
        if threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        if device == "cpu":
            torch.set_num_threads(threads)   # per process: this policy's evaluation worker
        if dtype not in DTYPES:
            raise ValueError(f"unknown dtype {dtype!r}; valid: {', '.join(DTYPES)}")
        model, stats, directory = load_checkpoint(spec, device=device, dtype=DTYPES[dtype])
        encoder = build_encoder(model.cfg.language, path=language_path, device="cpu")
        language = LanguageCache(encoder, model.cfg.language.max_tokens, cache_dir=lang_cache)
        return cls(model, stats, language, device=device, seed=seed, source=str(directory), noise_scale=noise_scale,
                   flow_steps=flow_steps, integrator=integrator, gripper=gripper)

    def metadata(self) -> dict[str, Any]:
        meta = super().metadata()
        meta.update({"name": "slim", "preset": self.model.cfg.name, "checkpoint": self.source,
                     "weights_sha256": weights_sha256(self.source),
                     "parameters": sum(p.numel() for p in self.model.parameters()),
                     "horizon": self.model.cfg.horizon, "flow_steps": self.flow_steps,
                     "integrator": self.integrator, "gripper": self.gripper,
                     "language_encoder": self.model.cfg.language.encoder, "device": self.device,
                     "dtype": str(next(self.model.parameters()).dtype).removeprefix("torch."),
                     # The sampling seed: each episode's own (its record's policy_seed); ``seed`` is the one
                     # used when a caller passes none.
                     "seed": self.seed, "seed_per_episode": True, "noise_scale": self.noise_scale,
                     "cpu_kernels": describe_cpu_kernels()})
        return meta

    def reset(self, instruction: str, seed: int | None = None) -> None:
        """Start an episode: its instruction, and its sampling seed (``seed``, the protocol's per-episode
        policy seed when the runner calls; the spec's ``seed`` when None)."""
        self._instruction = str(instruction)
        self.language.embed(self._instruction)       # encode once per episode, cached afterwards
        self.generator.manual_seed(self.seed if seed is None else int(seed))

    def act(self, observation: Mapping[str, Any]) -> np.ndarray:
        instruction = observation.get("instruction", self._instruction)
        if instruction is None:
            raise ValueError("no instruction: call reset(instruction) or pass observation['instruction']")
        views = np.stack([_view(observation, k) for k in VIEWS])[None]                 # (1, V, H, W, 3)
        proprio = np.asarray(observation.get("proprio"), dtype=np.float32)
        if proprio.shape != (PROPRIO_DIM,):
            raise ValueError(f"observation['proprio'] must have shape ({PROPRIO_DIM},), got {proprio.shape}")
        if self.stats.proprio is not None:
            proprio = self.stats.proprio.normalize(proprio)
        lang, lang_mask = self.language.batch([str(instruction)], self.device)          # (1, L, Dl), (1, L)
        chunk = predict_chunk(self.model, torch.from_numpy(views).to(self.device),
                              torch.from_numpy(proprio)[None].to(self.device), lang, lang_mask,
                              self.generator, self.noise_scale, self.flow_steps, self.integrator)   # (1, H, A)
        actions = self.stats.action.unnormalize(chunk[0].float().cpu().numpy())         # (H, A)
        if self.gripper == "binary":      # >= 0 closes: the demos' closure is +-1 except while releasing
            actions[:, GRIPPER] = np.where(actions[:, GRIPPER] >= 0.0, 1.0, -1.0)
        return np.clip(actions, -1.0, 1.0).astype(np.float32)


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    path, _, query = spec.partition("?")
    if not path:
        raise ValueError("slim: spec needs a checkpoint path, e.g. slim:runs/my_run")
    options: dict[str, Any] = {}
    for key, value in parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query)):
        if key not in SPEC_KEYS:
            raise ValueError(f"unknown slim: option {key!r}; valid: {', '.join(SPEC_KEYS)}")
        if key in NUMBER_SPEC_KEYS:
            kind, word = NUMBER_SPEC_KEYS[key]
            try:
                value = kind(value)
            except ValueError:
                raise ValueError(f"slim: option {key} must be {word}, got {value!r}") from None
        options[key] = value
    return path, options


def policy_from_spec(spec: str) -> Policy:
    path, options = parse_spec(spec)
    return SlimPolicy.load(path, **options)
