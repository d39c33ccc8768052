#!/usr/bin/env bash
# Regenerate docs/results/bsuite/: bsuite's memory_len (experiment=bsuite_memory_len: 20,000 training steps,
# 100 greedy episodes at the end) for each agent at its delays, seeds 0-9, one Hydra multirun per agent on
# the joblib launcher, then ibrl-report.  Run from the repository root (needs the benchmarks extra):
#     bash docs/results/bsuite/run.sh
# IBRL / IBRL_REPORT / SWEEP / JOBS override the commands, the sweep folder and the parallelism; NSM_DELAYS,
# RANDOM_DELAYS and USM_DELAYS the delays of the nsm, random and usm rows (the page's: what this machine had time
# for).  usm is McCallum's USM at its preset's defaults (nothing chosen for bsuite).
# The periodic evaluations are switched off here (train.eval_interval=0) only to save time: an
# evaluation plays a frozen copy on its own env, so the final figures are those of the preset's runs.
# The one setting chosen (the preset's metric.match_action=false) was chosen on seeds 100-102 (README.md).
# nsm_actions is McCallum's NSM as published (actions matched, metric.match_action=true).
set -euo pipefail
IBRL=${IBRL:-.venv/bin/ibrl}
IBRL_REPORT=${IBRL_REPORT:-.venv/bin/ibrl-report}
SWEEP=${SWEEP:-multirun/bsuite}
JOBS=${JOBS:-1}
NSM_DELAYS=${NSM_DELAYS:-30,100,50,10,1}
RANDOM_DELAYS=${RANDOM_DELAYS:-30,100}
USM_DELAYS=${USM_DELAYS:-30,100,10,1}
OUT=docs/results/bsuite
COMMON=(experiment=bsuite_memory_len hydra/launcher=joblib hydra.launcher.n_jobs="$JOBS" train.progress=false
        train.log_interval=0 train.eval_interval=0 output.checkpoint=false output.plots=false)

# name | delays | overrides
AGENTS=(
  "nsm_actions|1,5,10,20,30,50,100|agent=nsm metric.match_action=true"
  "nsm|$NSM_DELAYS|agent=nsm"
  "random|$RANDOM_DELAYS|agent=random"
  "usm|$USM_DELAYS|agent=usm"
)
for entry in "${AGENTS[@]}"; do
  IFS='|' read -r name delays rest <<< "$entry"
  read -r -a overrides <<< "$rest"
  nice -n 10 "$IBRL" -m "${overrides[@]}" "env.memory_length=$delays" "seed=range(10)" "${COMMON[@]}" \
      hydra.sweep.dir="$SWEEP/$name" > /dev/null
done
"$IBRL_REPORT" "$SWEEP" --out "$OUT" --ignore hydra.launcher.n_jobs train.eval_interval \
    --group-by agent metric.match_action env.memory_length --metrics accuracy eval_return_mean wall_seconds
# the runs evaluate only at the end, so the report's learning-curve plot has one point per group: left out
rm -f "$OUT"/learning_curves_*.png
sed -i '/^!\[learning_curves_/d' "$OUT/report.md"
