"""`slim-envs demos`: generate demonstrations with the scripted experts, resumably and deterministically.

Runs in rounds. Each round plans, for every (task, condition), the candidates the seed rule still needs
(``staging.plan``), runs them on the workers, and commits each result as it arrives (staged file, then
the attempts log line). A (task, condition) whose selection is final gets its task file built and its
staged files removed. Which candidates become demo_0, demo_1, ... depends only on the candidates'
outcomes, never on timing or worker count, so any interrupted and resumed run ends with the same files.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from slim_envs import protocol
from slim_envs.demos import layout, staging, worker
from slim_envs.demos.frames import check_codec
from slim_envs.demos.layout import DEFAULT_CODEC
from slim_envs.parallel import execute
from slim_envs.demos.h5write import build_task_file
from slim_envs.demos.record import CandidateKey
from slim_envs.evaluation.runner import check_run_identity
from slim_envs.progress import progress_bar

ZERO_KEPT_LIMIT = 10    # give up on a (task, condition) whose first this-many candidates all failed


@dataclasses.dataclass(frozen=True)
class DemoConfig:
    tasks: tuple[str, ...]
    conditions: tuple[str, ...]
    per_task: int
    out: str
    workers: int = 1
    backend: str = "local"
    ray_address: str | None = None
    image_size: int = 224
    render_mode: str = "fast"
    image_codec: str = DEFAULT_CODEC
    max_candidates: int | None = None     # default: 2 * per_task + 10

    @property
    def candidate_limit(self) -> int:
        return self.max_candidates if self.max_candidates is not None else 2 * self.per_task + 10

    def run_identity(self) -> dict:
        """What must match for demos already in the directory to be reused."""
        return {"kind": "slim-bench demos", "format_version": layout.FORMAT_VERSION,
                "protocol": protocol.PROTOCOL_VERSION, "image_size": self.image_size,
                "render_mode": self.render_mode, "image_codec": self.image_codec}


@dataclasses.dataclass
class StemReport:
    task: str
    condition: str
    demos: int = 0
    attempts: int = 0
    failures: int = 0
    status: str = "pending"    # built, exhausted, gave up, pending

    @property
    def success_rate(self) -> float | None:
        return (self.attempts - self.failures) / self.attempts if self.attempts else None


def generate(cfg: DemoConfig, *, show_progress: bool = True) -> list[StemReport]:
    if cfg.per_task < 1:
        raise ValueError(f"--per-task must be >= 1, got {cfg.per_task}")
    check_codec(cfg.image_codec)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    check_run_identity(out, cfg)
    stores = {(t, c): staging.StemStore(out, t, c) for t in cfg.tasks for c in cfg.conditions}
    reports = {cell: StemReport(*cell) for cell in stores}
    active = set()
    for cell, store in stores.items():
        store.prepare()
        _count(reports[cell], store.outcomes())
        built = len(store.built_candidates())
        if built >= cfg.per_task:   # never shrink a finished file: a smaller --per-task keeps what is there
            reports[cell].demos, reports[cell].status = built, "built"
        else:
            active.add(cell)
    kept = {cell: 0 for cell in stores}
    bar = None
    try:
        while active:
            todo = _plan_round(stores, active, reports, kept, cfg)
            if bar is None:   # created once the resumed count is known, so its ETA only counts new demos
                done = sum(r.demos if r.status == "built" else kept[c] for c, r in reports.items())
                bar = _progress_bar(len(stores) * cfg.per_task, done, show_progress)
            for outcome, image in execute(worker.init, (cfg.image_size, cfg.render_mode, cfg.image_codec), worker.run, todo,
                                          workers=cfg.workers, backend=cfg.backend, ray_address=cfg.ray_address):
                cell = (outcome["task"], outcome["condition"])
                stores[cell].commit(outcome, image)
                reports[cell].attempts += 1
                if staging.is_kept(outcome):
                    kept[cell] += 1
                    bar.update(1)
                else:
                    reports[cell].failures += 1
                bar.set_postfix_str(f"{outcome['task']}/{outcome['condition']}/{outcome['candidate']} "
                                    f"score={outcome['score']:g} failed={sum(r.failures for r in reports.values())}")
    finally:
        if bar is not None:
            bar.close()
    return [reports[cell] for cell in sorted(reports)]


def _plan_round(stores: dict, active: set, reports: dict, kept: dict, cfg: DemoConfig) -> list[CandidateKey]:
    """Build the files whose selection is final, retire the hopeless, and list the candidates to run."""
    todo: list[CandidateKey] = []
    for cell in sorted(active):
        store = stores[cell]
        outcomes = store.outcomes()
        sources = store.sources(outcomes)
        p = staging.plan(outcomes, set(sources), cfg.per_task, cfg.candidate_limit)
        kept[cell] = p.kept
        if p.complete:
            _build(store, p.selected, sources, cfg)
            reports[cell].demos, reports[cell].status = len(p.selected), "built"
            active.discard(cell)
        elif p.exhausted or _hopeless(outcomes):
            reports[cell].demos = p.kept
            reports[cell].status = "gave up" if _hopeless(outcomes) else "exhausted"
            active.discard(cell)
        else:
            todo += [CandidateKey(cell[0], cell[1], j) for j in p.todo]
    return todo


def _count(report: StemReport, outcomes: dict[int, dict]) -> None:
    report.attempts = len(outcomes)
    report.failures = sum(not staging.is_kept(r) for r in outcomes.values())


def _hopeless(outcomes: dict[int, dict]) -> bool:
    first = [outcomes.get(j) for j in range(ZERO_KEPT_LIMIT)]
    return all(r is not None and not staging.is_kept(r) for r in first)


def _build(store: staging.StemStore, selected: tuple[int, ...], sources: dict, cfg: DemoConfig) -> None:
    """Write the task file from the selection, unless it already holds exactly that selection."""
    if store.built_candidates() != list(selected):
        state_size = _state_size(sources[selected[0]])
        env_args = layout.env_args(store.task, store.condition, cfg.image_size, cfg.render_mode, state_size,
                                   image_codec=cfg.image_codec)
        build_task_file(store.final_path, [sources[j] for j in selected], env_args)
    store.clear_staged()


def _state_size(source) -> int:
    f, group = source()
    try:
        return int(group["states"].shape[1])
    finally:
        f.close()


def _progress_bar(total: int, initial: int, enabled: bool):
    return progress_bar(total=total, initial=min(initial, total), unit="demo", desc="demos", disable=not enabled)


def report_table(reports: list[StemReport]) -> str:
    lines = ["| task | condition | demos | attempts | failed | expert success | status |",
             "|---|---|---|---|---|---|---|"]
    for r in reports:
        rate = f"{100 * r.success_rate:.0f}%" if r.success_rate is not None else "-"
        lines.append(f"| {r.task} | {r.condition} | {r.demos} | {r.attempts} | {r.failures} | {rate} | {r.status} |")
    return "\n".join(lines)
