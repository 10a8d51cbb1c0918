"""Policies, factories and a reference openpi-style server used by the policy tests."""
