#!/usr/bin/env bash
# Regenerate docs/results/khepera/: the paper's experiment (experiment=khepera_paper, what a bare
# `ibrl` runs) in the paper room and in the shadow room, for the learners, the baselines and the
# pose_q oracle, seeds 0-9, as Hydra multiruns on the joblib launcher; then ibrl-report per room
# and the gamma-optimal reference (ibrl-plan).  Run from the repository root:
#     bash docs/results/khepera/run.sh        # 210 runs, ~25 CPU-minutes, 2 jobs at a time
# IBRL / IBRL_REPORT / IBRL_PLAN / SWEEP / JOBS override the commands, the sweep folder and the
# parallelism.  The settings of the variants were chosen on seeds 100-109 (README.md).
set -euo pipefail
IBRL=${IBRL:-.venv/bin/ibrl}
IBRL_REPORT=${IBRL_REPORT:-.venv/bin/ibrl-report}
IBRL_PLAN=${IBRL_PLAN:-.venv/bin/ibrl-plan}
SWEEP=${SWEEP:-multirun/khepera}
JOBS=${JOBS:-2}
OUT=docs/results/khepera
COMMON=("seed=range(10)" hydra/launcher=joblib hydra.launcher.n_jobs="$JOBS" train.progress=false
        train.log_interval=0 output.checkpoint=false)

# name | overrides (one multirun each; the name is the sweep subfolder)
VARIANTS=(
  "wnnm|agent=wnnm"
  "wnnm_novelty_replay|agent=wnnm policy=novelty policy.beta=0.5 update=wnnm_replay update.sweeps=3 update.gamma=0.8"
  "wnnm_novelty|agent=wnnm policy=novelty policy.beta=0.5 update.gamma=0.8"
  "wnnm_replay|agent=wnnm update=wnnm_replay update.sweeps=3 update.gamma=0.8"
  "nsm|agent=nsm"
  "nsm_novelty|agent=nsm policy=novelty policy.beta=0.5"
  "tabular_q|agent=tabular_q"
  "window_q|agent=window_q"
  "random|agent=random"
  "phototaxis|agent=phototaxis"
  "pose_q|agent=pose_q"
)

for room in paper shadow; do
  for variant in "${VARIANTS[@]}"; do
    name=${variant%%|*}
    read -r -a overrides <<< "${variant#*|}"
    if [[ $room == shadow && $name == phototaxis ]]; then
      continue  # deterministic, and not a learner: once is enough (paper room)
    fi
    "$IBRL" -m "${overrides[@]}" env.room="$room" "${COMMON[@]}" hydra.sweep.dir="$SWEEP/$room/$name" > /dev/null
  done
  "$IBRL_REPORT" "$SWEEP/$room" --out "$OUT/$room" --ignore hydra.launcher.n_jobs env.room \
      --group-by agent policy._target_ policy.beta update._target_ update.sweeps update.gamma --metrics \
      final_distance_mm_mean min_distance_mm_mean starts_reached mean_light dance_turns_at_end \
      dance_turns_on_way reflex_activations collisions neighbour_purity neighbour_distinct_states \
      train_reflex_activations wall_seconds
  "$IBRL_PLAN" env.room="$room" --out "$OUT/plan/$room"
done

# Figure-2-style plots, seed 0: WNNM with the novelty bonus and replay in each room, plain WNNM in the paper room
cp "$SWEEP/paper/wnnm/0/paths.png" "$OUT/paper/paths_wnnm.png"
cp "$SWEEP/paper/wnnm_novelty_replay/0/paths.png" "$OUT/paper/paths.png"
cp "$SWEEP/shadow/wnnm_novelty_replay/0/paths.png" "$OUT/shadow/paths.png"
