#!/usr/bin/env bash
# Regenerate docs/results/minigrid/: MiniGrid-MemoryS7-v0 (experiment=minigrid_memory: no arbiter, a greedy
# evaluation of 20 episodes) for nsm, wnnm and random at 10^4 steps (train.steps=10000), seeds 0-9, one
# Hydra multirun per agent on the joblib launcher, then ibrl-report.  Run from the repository root (needs
# the benchmarks extra):
#     bash docs/results/minigrid/run.sh
# LONG=1 also runs the preset's 10^5 steps (evaluations every 10^4) for nsm, wnnm and usm into 1e5/ (on
# the page: nsm and usm; wnnm was stopped for the time).  IBRL / IBRL_REPORT / SWEEP / JOBS override the commands,
# the sweep folder and the parallelism.
set -euo pipefail
IBRL=${IBRL:-.venv/bin/ibrl}
IBRL_REPORT=${IBRL_REPORT:-.venv/bin/ibrl-report}
SWEEP=${SWEEP:-multirun/minigrid}
JOBS=${JOBS:-1}
LONG=${LONG:-0}
OUT=docs/results/minigrid
COMMON=(experiment=minigrid_memory hydra/launcher=joblib hydra.launcher.n_jobs="$JOBS" train.progress=false
        train.log_interval=0 output.checkpoint=false output.plots=false)
REPORT=(--ignore hydra.launcher.n_jobs train.eval_interval train.steps --group-by agent
        --metrics success eval_return_mean eval_episode_length_mean neighbour_purity neighbour_distinct_states
        train_episodes wall_seconds)

for agent in nsm wnnm random usm; do
  nice -n 10 "$IBRL" -m "agent=$agent" "seed=range(10)" train.steps=10000 train.eval_interval=0 "${COMMON[@]}" \
      hydra.sweep.dir="$SWEEP/1e4/$agent" > /dev/null
done
"$IBRL_REPORT" "$SWEEP/1e4" --out "$OUT" "${REPORT[@]}"
if [[ $LONG == 1 ]]; then
  for agent in nsm wnnm usm; do
    nice -n 10 "$IBRL" -m "agent=$agent" "seed=range(10)" "${COMMON[@]}" hydra.sweep.dir="$SWEEP/1e5/$agent" > /dev/null
  done
  "$IBRL_REPORT" "$SWEEP/1e5" --out "$OUT/1e5" "${REPORT[@]}"
fi
# the runs evaluate only at the end, so the report's learning-curve plot has one point per group: left out
rm -f "$OUT"/learning_curves_*.png
sed -i '/^!\[learning_curves_/d' "$OUT/report.md"
