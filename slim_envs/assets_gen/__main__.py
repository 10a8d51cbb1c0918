"""`python -m slim_envs.assets_gen [--out DIR] [--check]`: regenerate the assets, or verify them."""
from __future__ import annotations

import argparse
import sys
import time

from . import check, default_assets_dir, generate


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m slim_envs.assets_gen", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None, help="assets directory (default: the repository's assets/)")
    parser.add_argument("--check", action="store_true",
                        help="regenerate into a temporary directory and compare with the committed manifest")
    args = parser.parse_args(argv)
    out = args.out or default_assets_dir()
    if args.check:
        problems = check(out)
        for line in problems:
            print(line, file=sys.stderr)
        print(f"{out}: {'OK' if not problems else f'{len(problems)} problem(s)'}")
        return 1 if problems else 0
    start = time.perf_counter()
    manifest = generate(out)
    size = sum(entry["size"] for entry in manifest["files"].values())
    print(f"wrote {len(manifest['files'])} files ({size / 1e6:.2f} MB) to {out} in "
          f"{time.perf_counter() - start:.1f} s; assets_sha256 {manifest['assets_sha256']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
