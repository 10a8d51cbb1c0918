"""Validation of a results.json against the protocol: everything is checked before anything is stored.

Rules (each failure is a problem naming what is wrong; any problem rejects the whole submission):
- the test split only (a ``--split val`` run is refused with one message saying so);
- protocol version equal to ``slim_envs.protocol.PROTOCOL_VERSION``; horizons equal to this package's;
- the declared grid equals the required one (the whole protocol by default, or the whole extended grid
  for a run of the extended conditions, which is never ranked; a run mixing both is refused); with
  ``allow_partial`` a sub-grid of it is accepted and the entry is marked partial;
- observation images of the protocol (size 224, fast render mode), or the entry is marked partial;
- package source and asset sha256 recorded; an asset hash other than the current assets' digest does
  not reject the entry but marks it "other assets" (its scores are not comparable with the board's),
- episodes: see ``episodes.py`` (fields, seeds, scores vs milestones, duplicates, missing, layouts);
- the aggregate recomputed from per_episode equals the recorded one exactly (results written before
  success rates were recorded lack ``aggregate.success_rate``: it is derived from per_episode, so its
  absence is accepted; a recorded one must be exact like the rest);
- action logs for all episodes or none, each (steps, 7) finite;
- the policy block says whether the policy used privileged observations.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
from pathlib import Path

from slim_envs import protocol
from slim_envs.evaluation.results import CI_METHOD, LEGACY_CI_METHOD, aggregate, sort_records
from slim_envs.leaderboard import action_logs
from slim_envs.leaderboard.episodes import HEX64, check_records, task_facts
from slim_envs.leaderboard.grid import Grid, full_grid_of
from slim_envs.assets_gen import assets_digest
from slim_envs.spec import IMAGE_SIZE

PROTOCOL_RENDER_MODE = "fast"
# Aggregate blocks added after results were first committed: derived from per_episode alone, so a results
# file without them (the committed reference entries, say) is complete; one that has them must be exact.
DERIVED_LATER = ("success_rate", "by_grid")
# Timings vary run to run; leaving them (and the run block) out of the content hash makes a re-run of
# the same evaluation count as the same content, so it cannot be submitted twice.
TIMING_FIELDS = ("wall_time_s", "policy_time_s", "sim_time_s")
MAX_LISTED = 25


class SubmissionError(ValueError):
    """A results file that cannot go on the board; the message lists every problem found."""

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        shown = self.problems[:MAX_LISTED]
        more = len(self.problems) - len(shown)
        text = "submission rejected, nothing stored:\n" + "\n".join(f"  - {p}" for p in shown)
        super().__init__(text + (f"\n  ... and {more} more problem(s)" if more else ""))


@dataclasses.dataclass
class Submission:
    """A results file that passed validation, with what the board derives from it."""
    results: dict
    content_sha256: str
    grid: Grid
    partial: bool
    assets_match: bool
    deviations: list[str]      # why the entry is shown apart from the ranked board (empty: it is not)
    uses_privileged: bool
    episodes: list[dict]
    action_logs: dict | None   # {(task, condition, trial): npy bytes}, None without logs


def load_results(path) -> tuple[dict, Path]:
    """(results, results directory) from a results.json path or a directory holding one."""
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    try:
        results = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"no results file at {path}") from None
    except json.JSONDecodeError as exc:
        raise SubmissionError([f"{path} is not valid JSON ({exc})"]) from None
    return results, path.parent


def content_sha256(results: dict) -> str:
    stripped = copy.deepcopy(results)
    stripped.pop("run", None)
    if isinstance(stripped.get("aggregate"), dict):   # derived from per_episode: with or without, one content
        for key in DERIVED_LATER:
            stripped["aggregate"].pop(key, None)
    records = [r for r in stripped.get("per_episode", []) if isinstance(r, dict)]
    for rec in records:
        for field in TIMING_FIELDS:
            rec.pop(field, None)
    # Episode order carries no meaning (workers finish in any order): hash them in a canonical order.
    stripped["per_episode"] = sorted(records, key=lambda r: json.dumps(r, sort_keys=True))
    text = json.dumps(stripped, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _declared_grid(proto: dict, problems: list[str]) -> Grid | None:
    tasks, conds, trials = proto.get("tasks"), proto.get("conditions"), proto.get("trials")
    if not (isinstance(tasks, list) and all(isinstance(t, str) for t in tasks)
            and isinstance(conds, list) and all(isinstance(c, str) for c in conds)
            and isinstance(trials, int) and not isinstance(trials, bool)):
        problems.append("protocol.tasks, protocol.conditions and protocol.trials must be lists of names and an "
                        "integer")
        return None
    return Grid(tuple(tasks), tuple(conds), trials)


def _check_provenance(proto: dict, problems: list[str]) -> None:
    if proto.get("version") != protocol.PROTOCOL_VERSION:
        problems.append(f"protocol version is {proto.get('version')!r}; this leaderboard takes version "
                        f"{protocol.PROTOCOL_VERSION} only")
    package = proto.get("package") if isinstance(proto.get("package"), dict) else {}
    if not isinstance(package.get("source_sha256"), str) or not HEX64.fullmatch(package["source_sha256"]):
        problems.append("protocol.package.source_sha256 (the benchmark's source hash) is missing or not a sha256")
    if not isinstance(proto.get("assets_sha256"), str) or not HEX64.fullmatch(proto["assets_sha256"]):
        problems.append("protocol.assets_sha256 (the assets' hash) is missing or not a sha256")
    versions = proto.get("versions") if isinstance(proto.get("versions"), dict) else {}
    if not versions.get("mujoco"):
        problems.append("protocol.versions.mujoco is missing")


def _check_horizons(proto: dict, grid: Grid, problems: list[str]) -> None:
    """Every task of the grid has its horizon recorded, equal to this package's; a recorded horizon of a
    task outside the grid (a run cut down to a sub-grid) must be right too, but its presence is no fault."""
    declared = proto.get("horizons")
    if not isinstance(declared, dict):
        problems.append("protocol.horizons is missing")
        return
    known = [t for t in declared if t in protocol.TASKS]
    horizons, _, _ = task_facts(tuple(dict.fromkeys([*grid.tasks, *known])))
    differ = [f"{t} recorded {declared[t]!r}, this package {h}" for t, h in horizons.items()
              if t in declared and declared[t] != h]
    missing = [t for t in grid.tasks if t not in declared]
    unknown = [t for t in declared if t not in protocol.TASKS]
    if differ:
        problems.append("protocol.horizons differ from this package's tasks: " + "; ".join(differ))
    if missing:
        problems.append(f"protocol.horizons has no horizon for {', '.join(missing)} (a task of the grid)")
    if unknown:
        problems.append(f"protocol.horizons names {', '.join(map(repr, unknown))}, not a task of the protocol")


def _diff_paths(recorded, recomputed, path: str = "aggregate") -> list[str]:
    """Paths where two JSON values differ, e.g. 'aggregate.grid.carrot_in_bowl.nominal'."""
    if isinstance(recorded, dict) and isinstance(recomputed, dict):
        out = []
        for key in list(recomputed) + [k for k in recorded if k not in recomputed]:
            if key not in recorded:
                out.append(f"{path}.{key} is missing (recomputed {recomputed[key]!r})")
            elif key not in recomputed:
                out.append(f"{path}.{key} is not part of an aggregate")
            else:
                out.extend(_diff_paths(recorded[key], recomputed[key], f"{path}.{key}"))
        return out
    if recorded != recomputed:
        return [f"{path} is {recorded!r} but per_episode gives {recomputed!r}"]
    return []


def _image_deviations(proto: dict) -> list[str]:
    out = []
    if proto.get("image_size") != IMAGE_SIZE:
        out.append(f"image size {proto.get('image_size')!r} (protocol {IMAGE_SIZE})")
    if proto.get("render_mode") != PROTOCOL_RENDER_MODE:
        out.append(f"render mode {proto.get('render_mode')!r} (protocol {PROTOCOL_RENDER_MODE!r})")
    return out


def validate_results(results, results_dir: Path | None, *, allow_partial: bool = False,
                     required: Grid | None = None) -> Submission:
    """The validated submission, or SubmissionError listing every problem. ``required`` is the grid a
    complete entry covers (by default the whole grid its conditions belong to: the ranked protocol
    grid, or the extended grid; tests pass a smaller one)."""
    problems: list[str] = []
    if not isinstance(results, dict) or not all(k in results for k in ("protocol", "policy", "per_episode",
                                                                       "aggregate")):
        raise SubmissionError(["a results file is an object with protocol, policy, per_episode and aggregate"])
    proto, policy = results["protocol"], results["policy"]
    if not isinstance(proto, dict) or not isinstance(policy, dict):
        raise SubmissionError(["protocol and policy must be objects"])
    if proto.get("split", "test") != "test":   # its seeds are another stream: say that, not 200 seed errors
        raise SubmissionError([f"results are from the {proto.get('split')!r} split (eval --split), the trials "
                               "for tuning; the leaderboard takes test-split results only (re-run without "
                               "--split)"])
    _check_provenance(proto, problems)
    grid = _declared_grid(proto, problems)
    if grid is None:
        raise SubmissionError(problems)
    kind = grid.kind
    if kind not in ("v1", "extended"):
        raise SubmissionError(problems + [
            "the run mixes the ranked grid's conditions with the extended grid's "
            f"({', '.join(grid.conditions)}); evaluate and submit them as two runs (--conditions all, "
            "--conditions extended)"])
    if proto.get("grid", kind) != kind:
        problems.append(f"protocol.grid says {proto.get('grid')!r} but the conditions are the {kind!r} grid's")
    subgrid_problems = grid.problems_as_subgrid_of(full_grid_of(kind))
    problems.extend(subgrid_problems)
    if subgrid_problems:
        raise SubmissionError(problems)
    grid = grid.in_protocol_order()
    required = (required or full_grid_of(kind)).in_protocol_order()
    deviations = []
    if grid != required:
        gap = grid.missing_from(required) or f"grid {grid.describe()} instead of {required.describe()}"
        if not allow_partial:
            problems.append(f"the grid is incomplete: it covers {grid.describe()} of the required "
                            f"{required.describe()} (missing {gap}); submit with --allow-partial to show it "
                            "as a partial entry")
        deviations.append(f"partial grid (missing {gap})")
    images = _image_deviations(proto)
    if images and not allow_partial:
        problems.append("off-protocol observations: " + "; ".join(images)
                        + "; submit with --allow-partial to show it apart")
    deviations.extend(images)
    partial = bool(deviations)
    _check_horizons(proto, grid, problems)
    if not isinstance(policy.get("uses_privileged"), bool):
        problems.append("policy.uses_privileged is missing: the board must show whether the policy used "
                        "privileged observations")
    episodes = check_records(results["per_episode"], grid, problems)
    if not problems:
        # The runner aggregates records in protocol order (its bootstrap depends on the order), so do we.
        recorded = results["aggregate"] if isinstance(results["aggregate"], dict) else {}
        # Results written before intervals were paired by trial say no ci_method: theirs is the legacy one.
        method = recorded.get("ci_method", LEGACY_CI_METHOD)
        if method not in (CI_METHOD, LEGACY_CI_METHOD):
            problems.append(f"aggregate.ci_method is {method!r}; this leaderboard knows {CI_METHOD!r}")
            method = CI_METHOD
        recomputed = aggregate(sort_records(episodes), ci_method=method)
        if isinstance(results["aggregate"], dict):
            for key in DERIVED_LATER:
                if key not in results["aggregate"]:
                    recomputed.pop(key)
        problems.extend(_diff_paths(results["aggregate"], recomputed))
    logs = action_logs.load_all(results_dir, episodes, problems)
    if problems:
        raise SubmissionError(problems)
    assets_match = proto["assets_sha256"] == assets_digest()
    if not assets_match:
        deviations.append(f"other assets (sha256 {proto['assets_sha256'][:12]}, current {assets_digest()[:12]})")
    return Submission(results=results, content_sha256=content_sha256(results), grid=grid, partial=partial,
                      assets_match=assets_match, deviations=deviations,
                      # Marked if it declared privileged use or was given the privileged facts (results of
                      # runs before the runner recorded ``privileged_given`` lack it: the declaration decides).
                      uses_privileged=policy["uses_privileged"] or policy.get("privileged_given") is True,
                      episodes=episodes, action_logs=logs)
