"""The board as data: ranked entries (whole protocol, current assets, action logs for every episode, and
replayed from those logs to their records by ``leaderboard verify`` or ``submit --verify``), entries
waiting for that replay (complete but not yet verified: their own list, never ranked), entries whose
replay failed (shown apart with what verify found), entries shown apart (partial grids, off-protocol observations or other assets), unverifiable entries
(no action logs, so no replay can check a single score; listed last, never ranked) and the extended
grid's entries (their own section and columns, never ranked: another grid is another question), each with its
statistics: progress ranks, the success rate (score 1) is shown beside it. Every output format is built from this, so show, render and JSON agree."""
from __future__ import annotations

import dataclasses

from slim_envs import protocol
from slim_envs.leaderboard.names import MAX_NOTES_CHARS, cell_text
from slim_envs.leaderboard.stats import Summary, summarize
from slim_envs.leaderboard.storage import Entry

PRIVILEGED_MARK = "P"


@dataclasses.dataclass(frozen=True)
class Row:
    rank: int | None      # None for entries shown apart
    entry: Entry
    summary: Summary

    def replay(self) -> str:
        """What verify said: replayed exactly, FAILED, not yet verified, or no action logs."""
        if not self.entry.has_action_logs:
            return "no logs"
        return {True: "verified", False: "FAILED", None: "not run"}[self.entry.verified]

    def as_dict(self) -> dict:
        e, s = self.entry, self.summary
        return {
            "rank": self.rank, "id": e.id, "name": cell_text(e.name), "notes": cell_text(e.notes, MAX_NOTES_CHARS),
            "policy": cell_text(e.policy_spec, 200),
            "uses_privileged": e.uses_privileged, "overall": s.overall, "overall_ci95": list(s.overall_ci),
            "by_condition": s.by_condition, "by_condition_ci95": {c: list(v) for c, v in s.by_condition_ci.items()},
            "by_task": s.by_task, "grid": s.grid,
            "success_rate": s.success, "success_rate_ci95": list(s.success_ci),
            "success_by_condition": s.success_by_condition,
            "success_by_condition_ci95": {c: list(v) for c, v in s.success_by_condition_ci.items()},
            "success_by_task": s.success_by_task,
            "episodes": len(e.scores), "errored_episodes": e.errored,
            "model_size_m": e.model_size_m, "latency_ms": e.latency_ms, "partial": e.partial,
            "assets_match": e.assets_match, "shown_apart_because": e.deviations, "replay": self.replay(),
            "has_action_logs": e.has_action_logs, "verification_failure": e.verification_note or None,
            "submitted_at": e.submitted_at, "package_sha256": e.package_sha256, "assets_sha256": e.assets_sha256,
            "mujoco_version": e.mujoco_version,
        }


@dataclasses.dataclass(frozen=True)
class Board:
    ranked: list[Row]
    apart: list[Row]
    unverifiable: list[Row] = dataclasses.field(default_factory=list)
    extended: list[Row] = dataclasses.field(default_factory=list)   # extended-grid entries, never ranked
    unverified: list[Row] = dataclasses.field(default_factory=list)   # complete, waiting for a verify
    failed: list[Row] = dataclasses.field(default_factory=list)       # their latest verify did not match

    @property
    def conditions(self) -> tuple[str, ...]:
        """The ranked grid's columns."""
        return tuple(protocol.CONDITIONS)

    @property
    def extended_conditions(self) -> tuple[str, ...]:
        """The extended section's columns: the extended grid's conditions any of its entries ran."""
        ran = {c for r in self.extended for c in r.entry.grid.conditions}
        return tuple(protocol.condition_order(ran))

    @property
    def rows(self) -> list[Row]:
        """Every entry, each section in its order (for entry pages)."""
        return self.ranked + self.not_ranked + self.extended

    @property
    def tasks(self) -> tuple[str, ...]:
        return tuple(protocol.TASKS)

    def as_dict(self) -> dict:
        return {"protocol_version": protocol.PROTOCOL_VERSION, "ranked": [r.as_dict() for r in self.ranked],
                "not_yet_verified": [r.as_dict() for r in self.unverified],
                "failed_verification": [r.as_dict() for r in self.failed],
                "shown_apart": [r.as_dict() for r in self.apart],
                "unverifiable": [r.as_dict() for r in self.unverifiable],
                "extended": [r.as_dict() for r in self.extended]}

    @property
    def not_ranked(self) -> list[Row]:
        return self.unverified + self.failed + self.apart + self.unverifiable


def _order(rows: list[Row]) -> list[Row]:
    """Best overall progress first; a tie goes to the higher lower bound, then the earlier entry."""
    return sorted(rows, key=lambda r: (-r.summary.overall, -r.summary.overall_ci[0], r.entry.id))


def build_board(entries: list[Entry]) -> Board:
    rows = [Row(None, e, summarize(e.scores, e.grid)) for e in entries]
    extended = _order([r for r in rows if r.entry.extended])
    rows = [r for r in rows if not r.entry.extended]
    ranked = _order([r for r in rows if r.entry.ranked])
    failed = _order([r for r in rows if r.entry.verified is False])
    unverified = _order([r for r in rows if r.entry.complete and r.entry.verified is None])
    apart = _order([r for r in rows if not r.entry.complete and r.entry.has_action_logs and r.entry.verified is not False])
    unverifiable = _order([r for r in rows if not r.entry.has_action_logs])
    numbered, rank = [], 0
    for i, row in enumerate(ranked):
        # Competition ranking: equal progress shares a rank (1, 2, 2, 4).
        if i == 0 or row.summary.overall != ranked[i - 1].summary.overall:
            rank = i + 1
        numbered.append(dataclasses.replace(row, rank=rank))
    return Board(ranked=numbered, apart=apart, unverifiable=unverifiable, extended=extended, unverified=unverified,
                 failed=failed)
