#!/usr/bin/env bash
# Installs the Debian packages headless MuJoCo rendering needs: EGL with Mesa's software driver, and
# OSMesa as the fallback. Idempotent; says what to install when it cannot do it itself.
set -euo pipefail
# EGL/Mesa (MUJOCO_GL=egl) and OSMesa (fallback) for headless rendering; chromium for the leaderboard
# page's browser test; postgresql so the leaderboard's PostgreSQL tests run instead of skipping.
pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libosmesa6 chromium postgresql)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  echo "setup: installing Debian packages for headless rendering: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null
  apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
elif command -v apt-get >/dev/null 2>&1 && command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
  sudo apt-get update -qq >/dev/null
  sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
else
  echo "setup: cannot install system packages here. Headless rendering needs: ${missing[*]}" >&2
  echo "setup: on Debian/Ubuntu run: sudo apt-get install ${missing[*]}" >&2
  echo "setup: (continuing; 'slim-envs doctor' reports which GL backend works)" >&2
fi
