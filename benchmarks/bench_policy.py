"""SLIM inference benchmark (the paper's protocol); a thin wrapper over `slim-policy bench`.

    python benchmarks/bench_policy.py --config tiny
    python benchmarks/bench_policy.py --config paper --calls 10 --warmup 2 --procs 1      # CPU, short
    python benchmarks/bench_policy.py --config paper --device cuda --dtype bf16            # full protocol
"""
import sys

from slim_policy.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
