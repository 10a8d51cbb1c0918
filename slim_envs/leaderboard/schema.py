"""The tables as of the latest schema version, for queries (``migrations`` creates them; a test checks
that the two agree column for column)."""
from __future__ import annotations

import sqlalchemy as sa

metadata = sa.MetaData()

submissions = sa.Table(
    "submissions", metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("name", sa.String(200), nullable=False),
    sa.Column("notes", sa.Text, nullable=False),
    sa.Column("policy_spec", sa.Text, nullable=False),
    sa.Column("policy_json", sa.Text, nullable=False),
    sa.Column("uses_privileged", sa.Boolean, nullable=False),
    sa.Column("protocol_version", sa.Integer, nullable=False),
    sa.Column("grid_tasks", sa.Text, nullable=False),
    sa.Column("grid_conditions", sa.Text, nullable=False),
    sa.Column("grid_trials", sa.Integer, nullable=False),
    sa.Column("partial", sa.Boolean, nullable=False),
    sa.Column("assets_match", sa.Boolean, nullable=False),
    sa.Column("deviations", sa.Text, nullable=False),
    sa.Column("assets_sha256", sa.String(64), nullable=False),
    sa.Column("package_sha256", sa.String(64), nullable=False),
    sa.Column("package_version", sa.String(40)),
    sa.Column("mujoco_version", sa.String(40), nullable=False),
    sa.Column("model_size_m", sa.Float),
    sa.Column("latency_ms", sa.Float),
    sa.Column("content_sha256", sa.String(64), nullable=False, unique=True),
    sa.Column("results_json", sa.Text, nullable=False),
    sa.Column("submitted_at", sa.String(32), nullable=False),
    sa.Column("has_action_logs", sa.Boolean, nullable=False, server_default=sa.false()),   # v2
)

episodes = sa.Table(
    "episodes", metadata,
    sa.Column("submission_id", sa.Integer, sa.ForeignKey("submissions.id", ondelete="CASCADE"), primary_key=True),
    sa.Column("task", sa.String(64), primary_key=True),
    sa.Column("condition", sa.String(64), primary_key=True),
    sa.Column("trial", sa.Integer, primary_key=True, autoincrement=False),
    sa.Column("seed", sa.String(20), nullable=False),
    sa.Column("perturbation_seed", sa.String(20), nullable=False),
    sa.Column("policy_seed", sa.String(20), nullable=False),
    sa.Column("score", sa.Float, nullable=False),
    sa.Column("milestones_json", sa.Text, nullable=False),
    sa.Column("steps", sa.Integer, nullable=False),
    sa.Column("error", sa.Text),
    sa.Column("layout_digest", sa.String(64), nullable=False),
    sa.Column("final_state_digest", sa.String(64), nullable=False),
    sa.Column("wall_time_s", sa.Float),
)

action_logs = sa.Table(   # v2
    "action_logs", metadata,
    sa.Column("submission_id", sa.Integer, primary_key=True),
    sa.Column("task", sa.String(64), primary_key=True),
    sa.Column("condition", sa.String(64), primary_key=True),
    sa.Column("trial", sa.Integer, primary_key=True, autoincrement=False),
    sa.Column("actions_npy", sa.LargeBinary, nullable=False),
    sa.Column("sha256", sa.String(64), nullable=False),
    sa.ForeignKeyConstraint(["submission_id", "task", "condition", "trial"],
                            ["episodes.submission_id", "episodes.task", "episodes.condition", "episodes.trial"],
                            ondelete="CASCADE"),
)

verifications = sa.Table(   # v2
    "verifications", metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("submission_id", sa.Integer, sa.ForeignKey("submissions.id", ondelete="CASCADE"), nullable=False,
              index=True),
    sa.Column("verified_at", sa.String(32), nullable=False),
    sa.Column("ok", sa.Boolean, nullable=False),
    sa.Column("episodes_checked", sa.Integer, nullable=False),
    sa.Column("mismatches", sa.Integer, nullable=False),
    sa.Column("package_sha256", sa.String(64), nullable=False),
    sa.Column("report_json", sa.Text, nullable=False),
)
