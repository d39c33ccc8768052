#!/usr/bin/env bash
# Regenerate docs/results/popgym/: instance-based agents and baselines on POPGym's Easy tasks
# (experiment=popgym: 10^5 training steps, a greedy evaluation of 10 episodes every 5,000 steps),
# one Hydra multirun per table on the joblib launcher, then ibrl-report and tables.py.
# Run from the repository root, with the benchmarks extra installed (pip install -e '.[benchmarks]'):
#     bash docs/results/popgym/run.sh            # all tables
#     bash docs/results/popgym/run.sh targets    # one table: targets | easy | deep
# (deep: ibrl against the recurrent deep baseline, deep_baseline.md; needs the deep extra too)
# IBRL / IBRL_REPORT / PYTHON / SWEEP / JOBS override the commands, the sweep folder and the
# parallelism (JOBS=1: the machine these were made on is shared).  Settings were chosen on
# seeds 100-102 (README.md); seeds 0-9 are reported.
set -euo pipefail
IBRL=${IBRL:-.venv/bin/ibrl}
IBRL_REPORT=${IBRL_REPORT:-.venv/bin/ibrl-report}
PYTHON=${PYTHON:-.venv/bin/python}
SWEEP=${SWEEP:-multirun/popgym}
JOBS=${JOBS:-1}
OUT=docs/results/popgym
COMMON=(experiment=popgym hydra/launcher=joblib hydra.launcher.n_jobs="$JOBS" train.progress=false
        train.log_interval=0 output.checkpoint=false output.plots=false)
TABLES=("${@:-targets easy}")
read -r -a TABLES <<< "${TABLES[*]}"

for table in "${TABLES[@]}"; do
  case $table in
    targets)  # the issue's targets, RepeatFirst and RepeatPrevious (Easy): every agent, 10 seeds
      # (usm's rows on these two tasks are the deep table's)
      agents=nsm_obs,nsm,wnnm,window_q,tabular_q,random tasks=RepeatPreviousEasy,RepeatFirstEasy seeds="range(10)" ;;
    easy)  # the other Easy tasks with discrete observations: fewer agents and seeds (compute)
      agents=nsm,nsm_obs,tabular_q,random seeds="range(3)"
      tasks=AutoencodeEasy,CountRecallEasy,HigherLowerEasy,MultiarmedBanditEasy,BattleshipEasy,ConcentrationEasy,MineSweeperEasy ;;
    deep)  # issue 19's target 2: ibrl's best agent against RecurrentPPO (--settings trained), 10^5 steps, 10 seeds
      # (a superset of the page's sweeps, which ran nsm_obs and usm on RepeatFirst/RepeatPrevious only, usm on the
      # seven others for seeds 0-2, and tabular_q on LabyrinthEscapeEasy too: deep_baseline.md)
      agents=nsm,nsm_obs,tabular_q,usm,random seeds="range(10)"
      tasks=AutoencodeEasy,RepeatPreviousEasy,RepeatFirstEasy,CountRecallEasy,MultiarmedBanditEasy,HigherLowerEasy,BattleshipEasy,ConcentrationEasy,MineSweeperEasy ;;
    *) echo "unknown table $table (targets | easy | deep)" >&2; exit 2 ;;
  esac
  nice -n 10 "$IBRL" -m agent="$agents" env.task="$tasks" seed="$seeds" "${COMMON[@]}" \
      hydra.sweep.dir="$SWEEP/$table" > /dev/null
  "$IBRL_REPORT" "$SWEEP/$table" --out "$OUT/$table" --section-by env.task --group-by agent \
      --ignore hydra.launcher.n_jobs --metrics normalised_return_mean solved_fraction steps_to_criterion wall_seconds
  # keep report.csv: ibrl-report's one learning-curve figure per env id mixes the tasks (all ibrl/POPGym-v0);
  # tables.py draws one per task
  rm -f "$OUT/$table/report.md" "$OUT/$table"/learning_curves_ibrl_*.png
  "$PYTHON" "$OUT/tables.py" "$SWEEP/$table" --steps 10000 100000 --plots "$OUT/$table" > "$OUT/$table/tables.txt"  # a Markdown table (.txt: not a docs page)
  if [ "$table" = deep ]; then  # the baseline's rows (resumable, skips the rows already in the CSV), then the comparison
    nice -n 10 "$PYTHON" benchmarks/deep_baseline.py --settings trained --tasks ${tasks//,/ } --seeds 0 1 2 3 4 5 6 7 8 9 \
        --budgets 10000 100000 --eval-episodes 10 > /dev/null
    "$PYTHON" "$OUT/compare.py" "$SWEEP/$table" --baseline "$OUT/deep_baseline.csv" --settings trained \
        --steps 10000 100000 > "$OUT/$table/comparison.txt"
  fi
done
