#!/usr/bin/env bash
# Choose the settings of the new update/exploration variants of the comparison (issue #10) on
# seeds 100-109 ONLY (the table reports seeds 0-9): every shipped .POMDP problem, with the
# per-problem settings of run.sh, x {wnnm + update=wnnm_replay update.sweeps=1,3;
# wnnm, nsm + policy=novelty policy.beta=0.3,1} = 300 runs, then ibrl-report into $SWEEPS
# (default multirun/comparison_tuning), its report.csv copied to tuning.csv here.  Run from
# the repository root:
#     bash docs/results/comparison/tune_variants.sh
# The chosen settings are the VARIANTS of run.sh; the numbers are in README.md.
set -euo pipefail
IBRL=${IBRL:-.venv/bin/ibrl}
IBRL_REPORT=${IBRL_REPORT:-.venv/bin/ibrl-report}
SWEEPS=${SWEEPS:-multirun/comparison_tuning}
JOBS=${JOBS:-1}
PROBLEMS=${PROBLEMS:-"mccallum_maze cheese_maze maze4x3 tiger shuttle"}

# settings() of run.sh, with seeds 100-109 instead of 0-9
source <(sed -n '/^settings() {/,/^}/p' docs/results/comparison/run.sh)
COMMON=(train.progress=false train.log_interval=0
        train.checkpoint_interval=0 output.checkpoint=false output.plots=false
        "seed=range(100,110)" hydra/launcher=joblib hydra.launcher.n_jobs="$JOBS")

for p in $PROBLEMS; do
  read -r -a extra <<< "$(settings "$p")"
  "$IBRL" -m env="$p" agent=wnnm update=wnnm_replay update.sweeps=1,3 "${COMMON[@]}" "${extra[@]}" \
      hydra.sweep.dir="$SWEEPS/$p/replay"
  "$IBRL" -m env="$p" agent=wnnm,nsm policy=novelty policy.beta=0.3,1 "${COMMON[@]}" "${extra[@]}" \
      hydra.sweep.dir="$SWEEPS/$p/novelty"
done

"$IBRL_REPORT" "$SWEEPS" --group-by agent agent.update.sweeps agent.policy.beta --section-by env.id \
    --metrics eval_return_mean
cp "$SWEEPS/report.csv" docs/results/comparison/tuning.csv
