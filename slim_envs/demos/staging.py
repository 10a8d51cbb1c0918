"""Per-(task, condition) bookkeeping of candidates: what was tried, what was kept, what to run next.

On disk, under the output directory:
    attempts/<stem>.jsonl        one line per finished candidate (kept or not), appended and fsynced
    .staging/<stem>/<j>.hdf5     a kept candidate's demo, until it is copied into <stem>.hdf5

A kept candidate's staged file is renamed into place BEFORE its line is appended, so a line always
means its data is complete; a crash between the two only costs re-running that candidate. Everything
here is a pure function of the files, so a resumed run makes the same decisions as an uninterrupted one.
"""
from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import h5py

from slim_envs.demos import layout
from slim_envs.demos.h5write import DemoSource, existing_source, staged_source, write_bytes_atomic
from slim_envs.evaluation.runner import load_episodes

KEPT_SCORE = 1.0


def is_kept(outcome: dict) -> bool:
    return outcome.get("error") is None and float(outcome["score"]) >= KEPT_SCORE


@dataclasses.dataclass
class StemStore:
    out: Path
    task: str
    condition: str

    @property
    def stem(self) -> str:
        return layout.file_stem(self.task, self.condition)

    @property
    def log_path(self) -> Path:
        return self.out / "attempts" / f"{self.stem}.jsonl"

    @property
    def staging_dir(self) -> Path:
        return self.out / ".staging" / self.stem

    @property
    def final_path(self) -> Path:
        return self.out / layout.file_name(self.task, self.condition)

    def staged_path(self, index: int) -> Path:
        return self.staging_dir / f"{index:06d}{layout.SUFFIX}"

    # ------------------------------------------------------------------ reading
    def prepare(self) -> None:
        """Create the directories, drop temp files of an interrupted write, and rewrite a torn log."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self.staging_dir.mkdir(parents=True, exist_ok=True)
        for tmp in self.staging_dir.glob("*.tmp"):
            tmp.unlink()
        if self.log_path.exists():
            kept = load_episodes(self.log_path)
            tmp = self.log_path.with_name(self.log_path.name + ".tmp")
            tmp.write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in kept))
            os.replace(tmp, self.log_path)

    def outcomes(self) -> dict[int, dict]:
        return {int(r["candidate"]): r for r in load_episodes(self.log_path)}

    def built_candidates(self) -> list[int]:
        """Candidate indices of the demos in the built task file, in demo order ([] if none)."""
        if not self.final_path.exists():
            return []
        with h5py.File(self.final_path, "r") as f:
            data = f["data"]
            return [int(data[n].attrs["candidate"]) for n in layout.sorted_demo_names(data.keys())]

    def sources(self, outcomes: dict[int, dict]) -> dict[int, DemoSource]:
        """Where the data of each kept candidate can be read from (staged file or built task file)."""
        out: dict[int, DemoSource] = {}
        for i, j in enumerate(self.built_candidates()):
            out[j] = existing_source(self.final_path, layout.demo_name(i))
        for j, rec in outcomes.items():
            if is_kept(rec) and self.staged_path(j).exists():
                out[j] = staged_source(self.staged_path(j))
        return out

    # ------------------------------------------------------------------ writing
    def commit(self, outcome: dict, image: bytes | None) -> None:
        if image is not None:
            write_bytes_atomic(self.staged_path(int(outcome["candidate"])), image)
        with open(self.log_path, "a") as log:
            log.write(json.dumps(outcome, sort_keys=True) + "\n")
            log.flush()
            os.fsync(log.fileno())

    def clear_staged(self) -> None:
        for path in self.staging_dir.glob(f"*{layout.SUFFIX}"):
            path.unlink()


@dataclasses.dataclass(frozen=True)
class Plan:
    selected: tuple[int, ...]     # candidate indices of demo_0, demo_1, ...; () until nothing is scheduled
    todo: tuple[int, ...]         # candidates to run next
    kept: int                     # kept candidates found so far (for progress)
    complete: bool                # selected holds per_task demos
    exhausted: bool               # fewer than per_task kept among all max_candidates candidates


def plan(outcomes: dict[int, dict], available: set[int], per_task: int, max_candidates: int) -> Plan:
    """The seed rule: walk j = 0, 1, 2, ... (below ``max_candidates``). A candidate with an outcome that was
    not kept is skipped; a kept one whose data exists counts; any other is scheduled to run. The walk stops
    once the counted plus scheduled candidates reach ``per_task``, so nothing runs that the rule might not
    need. The selection (demo_0, demo_1, ...) is final only when nothing before it is still scheduled.
    """
    kept: list[int] = []
    todo: list[int] = []
    for j in range(max_candidates):
        if len(kept) + len(todo) >= per_task:
            break
        rec = outcomes.get(j)
        if rec is not None and not is_kept(rec):
            continue
        if rec is not None and j in available:
            kept.append(j)
        else:
            todo.append(j)
    complete = not todo and len(kept) >= per_task
    return Plan(selected=tuple(kept) if not todo else (), todo=tuple(todo), kept=len(kept), complete=complete,
                exhausted=not todo and not complete)
