"""Protocol version 3: tasks, conditions, and the documented seed derivation.

Version 3 changed the detectors, not the episodes: the milestones mean what the instruction says, in the
objects' own frames. "In the bowl" needs an upright bowl and the carrot inside it in the bowl's frame;
"wiped" needs the felt facing the board, pressing on it (four times the eraser's weight) and the cell inside
the felt's block; "stacked" accepts every statically stable, correctly ordered block stack (the centre of
mass over the support polygon) and the first milestone asks for blue on the table; "released" means no
part of the robot (arm links too) touches the object; "out of the slot" is measured along the toaster's
own axis. The physics and the seeds are version 2's, so version 2 entries are re-scored from their action
logs (``slim-envs leaderboard rescore``) rather than re-run; their stored scores are not comparable with
version 3's and the leaderboard refuses (or, already stored, marks) them.

Version 2 (simulation core v2) changed the episodes, not the trials: the arm and finger commands are set
once per control step and tracked inside MuJoCo, the numerics no longer depend on the CPU, the proprio
quaternion keeps the home orientation's hemisphere, and the eraser's felt has stiff contacts with the
hand. The seed derivation below is version 1's, unchanged (``SEED_SCHEME``), so trial i has the same
layout as in version 1; results of version 1 cannot be compared with version 2's and the leaderboard
refuses them.

Seeds are a stable hash, never Python's ``hash`` (salted per process) and never global RNG state:

    seed(namespace, *parts) = int.from_bytes(sha256("slim-bench/v1/" + "/".join([namespace, *parts]))[:8], "little")

- task-object layout of evaluation trial i:   seed("layout", task, str(i))
- perturbation of trial i under a condition:  seed("perturbation", task, str(i), condition)
- policy-side randomness of the episode:      seed("policy", task, str(i), condition)
- observation noise of step k of trial i:     default_rng([seed("observation", task, str(i), condition), k])
- demonstration j (never an evaluation trial): seed("demo-layout", task, str(j)) etc.
- validation trial i (``--split val``):        seed("val-layout", task, str(i)) etc.: layouts of their own,
  neither a test trial nor a demonstration, for choosing settings (replanning, checkpoints) without
  looking at the test trials. The board takes test-split results only.

Because the layout seed does not include the condition, trial i has the same object layout in every
condition (paired twins); the perturbation draws from its own stream so it cannot shift the layout.

A composition ``a+b`` applies a and b, each with the scene, perturbation and observation seeds it has
alone (``condition`` = "a", then "b"), so ``background+lighting`` shows exactly the textures of
``background`` and the lights of ``lighting`` on the same trial. Its policy seed (and the
``perturbation_seed`` its episode records carry, by the same rule as every condition's) has the composed
name; the parts' seeds follow from their own names. The extended grid's conditions (``EXTENDED_GRID``)
use the same derivation; they are not ranked.
"""
from __future__ import annotations

import dataclasses
import hashlib
import numbers

PROTOCOL_VERSION = 3
SEED_SCHEME = "slim-bench/v1"   # the seed hash's prefix; kept from protocol 1 so layouts stay the same
TASKS = ("carrot_in_bowl", "plate_stack", "toast_to_plate", "block_stack", "wipe_board")
CONDITIONS = ("nominal", "background", "lighting", "distractor")   # the ranked grid (protocol v1's four)
#: the extended grid's single conditions (one file each); not ranked: the board shows them in a section of
#: their own. Any ``a+b`` of conditions is a condition too (``split_composition``).
EXTENDED_CONDITIONS = ("camera", "robot_init", "language", "noise", "appearance", "dynamics")
EXTENDED_COMPOSITIONS = ("background+lighting",)   # the compositions the extended grid measures
EXTENDED_GRID = EXTENDED_CONDITIONS + EXTENDED_COMPOSITIONS
ALL_CONDITIONS = CONDITIONS + EXTENDED_CONDITIONS   # every single condition, in the order they are listed
COMPOSE = "+"
GRIDS = ("v1", "extended", "v1+extended")   # what results.json's protocol.grid may say
TRIALS_PER_CELL = 10
MILESTONE_SCORES = (0.0, 0.5, 1.0)
FULL_SCORE = MILESTONE_SCORES[-1]   # a trial that scores it succeeded (the success rate counts these)
SPLITS = ("test", "val")     # "test": the evaluation trials every reported number uses; "val": for tuning


def stable_seed(namespace: str, *parts: str) -> int:
    """A 64-bit seed from a documented, process-independent hash of its parts."""
    text = "/".join((SEED_SCHEME, namespace, *map(str, parts)))
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest()[:8], "little")


#: the seed streams: "test" and "val" are the evaluation splits; "demo" is the demonstrations' own stream
SEED_STREAMS = SPLITS + ("demo",)


def seed_stream(demo: bool, split: str) -> str:
    """The seed stream of the older ``demo=, split=`` keywords."""
    check_name("split", split, SPLITS)
    if demo:
        if split != "test":
            raise ValueError(f"demo=True has its own seed stream; it takes no split (got {split!r})")
        return "demo"
    return split


def scene_seed(task: str, condition: str) -> int:
    """The seed of a condition's scene edits (before compile): trial-independent, so one compiled scene
    serves every trial."""
    return stable_seed("scene", task, condition)


@dataclasses.dataclass(frozen=True)
class EpisodeSeeds:
    """Every seed of one episode, derived in this one place; the task draws from them and the episode
    record reports them (``record()``).

    ``split`` names the seed stream: "test" (the protocol's trials), "val" (held-out tuning trials) or
    "demo" (demonstration candidates, never an evaluation trial)."""

    task: str
    trial: int
    condition: str = "nominal"
    split: str = "test"

    def __post_init__(self):
        object.__setattr__(self, "trial", check_trial(self.trial))
        check_name("seed stream", self.split, SEED_STREAMS)

    def _namespace(self, kind: str) -> str:
        return kind if self.split == "test" else f"{self.split}-{kind}"

    @property
    def layout(self) -> int:
        """Task-object layout; no condition in it, so trial i has one layout in every condition."""
        return stable_seed(self._namespace("layout"), self.task, str(self.trial))

    @property
    def perturbation(self) -> int:
        """The condition's per-episode draws (its own stream: it cannot shift the layout)."""
        return stable_seed(self._namespace("perturbation"), self.task, str(self.trial), self.condition)

    @property
    def observation(self) -> int:
        """Per-step draws of a condition that acts on observations (sensor noise): step k of the episode
        draws from ``numpy.random.default_rng([observation, k])``, so the bits depend on nothing else."""
        return stable_seed(self._namespace("observation"), self.task, str(self.trial), self.condition)

    @property
    def policy(self) -> int:
        """Passed to ``policy.reset(instruction, seed=...)``."""
        return stable_seed(self._namespace("policy"), self.task, str(self.trial), self.condition)

    @property
    def scene(self) -> int:
        return scene_seed(self.task, self.condition)

    def record(self) -> dict[str, int]:
        """The seed fields of an episode record (results.json ``per_episode``)."""
        return {"seed": self.layout, "perturbation_seed": self.perturbation, "policy_seed": self.policy}


def episode_seeds(task: str, trial: int, condition: str = "nominal", stream: str = "test") -> EpisodeSeeds:
    """The seeds of one episode of a seed stream ("test", "val" or "demo"): what the environment's episode
    (``slim_envs.episode_state``) draws from and records, and what a record is checked against."""
    return EpisodeSeeds(task, trial, condition, stream)


# The single seeds by name (the documented derivation above); the same numbers as EpisodeSeeds's.
def layout_seed(task: str, trial: int, *, demo: bool = False, split: str = "test") -> int:
    return EpisodeSeeds(task, trial, split=seed_stream(demo, split)).layout


def perturbation_seed(task: str, trial: int, condition: str, *, demo: bool = False, split: str = "test") -> int:
    return EpisodeSeeds(task, trial, condition, seed_stream(demo, split)).perturbation


def policy_seed(task: str, trial: int, condition: str, *, demo: bool = False, split: str = "test") -> int:
    return EpisodeSeeds(task, trial, condition, seed_stream(demo, split)).policy


def check_trial(trial) -> int:
    """``trial`` as an int if it is an integer >= 0, else a ValueError in one sentence. Floats are refused
    even when whole: the seeds hash the trial's text, so 0.0 would name another layout than 0."""
    if isinstance(trial, bool) or not isinstance(trial, numbers.Integral):
        raise ValueError(f"trial must be an integer >= 0, got {trial!r} ({type(trial).__name__})")
    if trial < 0:
        raise ValueError(f"trial must be an integer >= 0, got {trial}")
    return int(trial)


def check_name(kind: str, name: str, valid: tuple[str, ...] | list[str]) -> str:
    """Return ``name`` if valid, else raise a ValueError that lists the valid names."""
    if name not in valid:
        raise ValueError(f"unknown {kind} {name!r}; valid {kind}s: {', '.join(valid)}")
    return name


def split_composition(name: str, valid: tuple[str, ...]) -> tuple[str, ...]:
    """The single conditions of ``name`` ("a" or "a+b+..."), each checked against ``valid`` (in their
    canonical order). Rules, each refused with one sentence:
    - every part is a known condition (the error lists the valid ones); no empty part;
    - no part twice (a perturbation applied twice would draw from the same stream twice);
    - ``nominal`` is no perturbation, so it is not a part of a composition (use the other part alone);
    - parts in ``valid``'s order (``lighting+background`` is spelled ``background+lighting``): one name
      per perturbation, so its cells, seeds and results never split across two spellings."""
    parts = tuple(name.split(COMPOSE))
    if len(parts) == 1:
        return (check_name("condition", name, valid),)
    if any(not p for p in parts):
        raise ValueError(f"condition {name!r} has an empty part; write conditions joined by '+', e.g. "
                         "background+lighting")
    for p in parts:
        check_name("condition", p, valid)
    if len(set(parts)) != len(parts):
        raise ValueError(f"condition {name!r} names a condition twice")
    if "nominal" in parts:
        rest = COMPOSE.join(p for p in parts if p != "nominal")
        raise ValueError(f"condition {name!r}: nominal is no perturbation and is not part of a composition; "
                         f"use {rest!r}")
    canonical = tuple(sorted(parts, key=valid.index))
    if canonical != parts:
        raise ValueError(f"condition {name!r}: write the parts in the listed order, {COMPOSE.join(canonical)!r}")
    return parts


def grid_of(conditions) -> str:
    """Which grid a set of conditions covers: "v1" (the ranked four only), "extended" (none of them) or
    "v1+extended" (both)."""
    v1 = [c for c in conditions if c in CONDITIONS]
    if len(v1) == len(list(conditions)):
        return "v1"
    return "v1+extended" if v1 else "extended"


def condition_order(conditions) -> list[str]:
    """``conditions`` without repeats in the listed order: the ranked grid's, the extended grid's, then
    any other (compositions and outside conditions) alphabetically."""
    listed = CONDITIONS + EXTENDED_GRID
    seen = list(dict.fromkeys(conditions))
    return [c for c in listed if c in seen] + sorted(c for c in seen if c not in listed)
