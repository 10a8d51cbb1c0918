"""Scoring any policy on the protocol: episodes, the parallel/resumable runner, results and tables."""
