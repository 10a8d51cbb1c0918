#!/usr/bin/env bash
# LeRobot's ACT as an outside baseline (issue 28): export the demos, train with lerobot-train for the same
# wall time as slim-cpu-kp (1 h 52 min, one thread), score through the protocol, submit.
#
#   scripts/lerobot_act.sh venv            # build the LeRobot virtualenv (slim_envs/policies/lerobot/venv.py)
#   scripts/lerobot_act.sh export          # demos -> LeRobotDataset v3.0 at $SIZE px
#   scripts/lerobot_act.sh train           # start, or resume, until the run holds $BUDGET s of training
#   scripts/lerobot_act.sh status          # checkpoints with their step, samples seen and wall time
#   scripts/lerobot_act.sh val [TRIALS]    # the checkpoint within the budget on the val split, nominal
#   scripts/lerobot_act.sh test            # the ranked grid on the test split, with action logs
#   scripts/lerobot_act.sh submit          # onto the board as $NAME, then compare and ood
#
# Settings (environment): DEMOS, SIZE, BATCH, BUDGET, CORE, VENV, DATA, RUN, REPLAN, NAME; defaults below.
# Training pins itself to core $CORE with one torch thread; evaluation uses $WORKERS workers.
set -euo pipefail
REPO="$(cd "$(dirname "$0")/.." && pwd)"
DEMOS="${DEMOS:-data/demos}"
SIZE="${SIZE:-96}"
BATCH="${BATCH:-8}"
BUDGET="${BUDGET:-6720}"              # seconds: slim-cpu-kp's two stages (11 min + 1 h 41 min)
CORE="${CORE:-0}"
VENV="${VENV:-${SLIM_LEROBOT_VENV:-$HOME/.cache/slim-bench/lerobot-venv}}"
DATA="${DATA:-runs/lerobot-$SIZE}"
RUN="${RUN:-runs/act-$SIZE-b$BATCH}"
SAVE_FREQ="${SAVE_FREQ:-200}"         # steps between checkpoints: the time after the last one is lost at a stop
REPLAN="${REPLAN:-}"                  # empty: the policy's n_action_steps (LeRobot's default 100)
WORKERS="${WORKERS:-2}"
NAME="${NAME:-lerobot-act-cpu}"
export SLIM_LEROBOT_VENV="$VENV" PYTHONPATH="$REPO${PYTHONPATH:+:$PYTHONPATH}" OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

# LeRobot's ACT with its defaults (chunk_size 100, n_action_steps 100, ResNet-18, dim_model 512), except:
# no ImageNet download (the backbone trains from scratch), our dataset's own image statistics, CPU, one
# process (no dataloader workers on a single core), no hub, no wandb.
ACT_ARGS=(--policy.type=act --policy.device=cpu --policy.push_to_hub=false
          --policy.pretrained_backbone_weights=null
          --dataset.repo_id=slim-bench/demos "--dataset.root=$DATA" --dataset.use_imagenet_stats=false
          "--batch_size=$BATCH" --num_workers=0 "--save_freq=$SAVE_FREQ" --log_freq=50 --wandb.enable=false
          --seed=1000)

checkpoint_in_budget() {
  python3 -c "import sys; from pathlib import Path; from slim_envs.policies.lerobot.train import checkpoint_within
found = checkpoint_within(Path(sys.argv[1]), float(sys.argv[2]))
sys.exit('no checkpoint within the budget yet') if found is None else print(Path(sys.argv[1]) / 'train/checkpoints' / found[0])" \
    "$RUN" "$BUDGET"
}

replan_args() { if [ -n "$REPLAN" ]; then echo "--replan $REPLAN"; fi; }

case "${1:-}" in
  venv)   python3 -m slim_envs.policies.lerobot.venv "$VENV" ;;
  export) slim-envs demos export "$DEMOS" --format lerobot --image-size "$SIZE" --out "$DATA" ;;
  train)
    if [ -L "$RUN/train/checkpoints/last" ]; then extra=(); else extra=(-- "${ACT_ARGS[@]}"); fi
    taskset -c "$CORE" python3 -m slim_envs.policies.lerobot.train "$RUN" --budget-s "$BUDGET" --venv "$VENV" "${extra[@]}" ;;
  status)
    python3 -c "import json, sys; s = json.load(open(sys.argv[1]))
for name, r in sorted(s['checkpoints'].items()): print(name, 'step', r['step'], 'samples', r['step'] * int(sys.argv[2]), 'wall_s', r['wall_s'])
for x in s['sessions']: print('session', x['started'], 'from', x['from_wall_s'], 's; ran', x.get('seconds'), 's; stopped by budget:', x.get('stopped_by_budget'))" \
      "$RUN/budget.json" "$BATCH" ;;
  val)
    ckpt="$(checkpoint_in_budget)"
    slim-envs eval --policy "lerobot:$ckpt" --split val --tasks all --conditions nominal --trials "${2:-4}" \
      --workers "$WORKERS" $(replan_args) --out "$RUN/val-$(basename "$ckpt")${REPLAN:+-r$REPLAN}" ;;
  test)
    ckpt="$(checkpoint_in_budget)"
    slim-envs eval --policy "lerobot:$ckpt" --tasks all --conditions all --trials 10 --workers "$WORKERS" \
      $(replan_args) --record-actions --out "$RUN/test-$(basename "$ckpt")" ;;
  submit)
    ckpt="$(checkpoint_in_budget)"
    notes="$(python3 -c "import json, sys; r = json.load(open(sys.argv[1]))['checkpoints'][sys.argv[2]]
print(f'LeRobot 0.4.4 lerobot-train --policy.type=act (its defaults: chunk_size 100, n_action_steps 100, ResNet-18 from '
      f'scratch, dim_model 512, lr 1e-5), our image stats, {sys.argv[3]} px, batch {sys.argv[4]}: {r[\"step\"]} steps, '
      f'{r[\"step\"] * int(sys.argv[4])} samples, {r[\"wall_s\"] / 60:.0f} min on one CPU thread; replan {sys.argv[5] or \"whole chunk\"}')" \
      "$RUN/budget.json" "$(basename "$ckpt")" "$SIZE" "$BATCH" "$REPLAN")"
    slim-envs leaderboard submit "$RUN/test-$(basename "$ckpt")/results.json" --name "$NAME" --notes "$notes"
    slim-envs leaderboard compare "$NAME" slim-cpu-kp-swa
    slim-envs leaderboard ood "$NAME" ;;
  *) sed -n '2,16p' "$0"; exit 2 ;;
esac
