"""Train LeRobot's policies on the benchmark's demonstrations and score them on the protocol.

- ``slim_envs.policies.lerobot.venv``: the LeRobot virtualenv recipe (``python -m slim_envs.policies.lerobot.venv``).
- ``slim_envs.policies.lerobot.train``: ``lerobot-train`` for a wall-time budget, resumable (``python -m slim_envs.policies.lerobot.train``).
- ``slim_envs.policies.lerobot.policy``: the ``lerobot:CHECKPOINT`` policy spec (entry point of group ``slim_envs.policies``).
- ``slim_envs.policies.lerobot.mapping``: observation -> LeRobot frame, chunk handling (shared by both processes).
- ``slim_envs/policies/lerobot/server.py``: the policy server that runs inside the LeRobot virtualenv.

Nothing here is imported by slim_envs, and importing this package imports nothing.
"""
