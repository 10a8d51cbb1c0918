"""The local leaderboard: validated submissions of results.json files, stored per episode in a database.

Modules, one job each:
- ``grid``: the episode grid a submission must cover, derived from ``slim_envs.protocol``.
- ``validate`` / ``episodes`` / ``action_logs``: the checks a results file must pass before anything is stored.
- ``schema`` / ``migrations`` / ``db`` / ``storage``: the versioned database (SQLite by default, any
  SQLAlchemy URL) and the transactions that read and write it; ``connect`` opens it (migrated, and the
  default board seeded with the ``references``).
- ``stats``: paired bootstrap intervals and the paired test of ``compare``.
- ``board`` / ``tables`` / ``render``: the ranked board as text, Markdown, JSON, HTML and a bar chart.
- ``verify``: replay of recorded action logs in the simulator.
- ``cli``: ``slim-envs leaderboard {submit,show,compare,verify,render}``.
"""
