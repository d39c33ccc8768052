#!/usr/bin/env bash
# Regenerate docs/results/continuous/: CartPole-v1, the Khepera room with continuous observations
# and highway-env with its Kinematics observation, for the instance-based presets and the
# baselines, seeds 0-9, as Hydra multiruns; then ibrl-report per env (tables + learning curves).
# Run from the repository root:
#     bash docs/results/continuous/run.sh [cartpole] [khepera] [highway]   # default: all three
# 170 runs; on a shared 2-core machine, one job at a time: CartPole ~20 min, Khepera ~12 min,
# highway-env (~10 steps/s) about an hour.  Then tables.py prints the README's tables.
# popgym / acrobot (README, "Memory"): 90 more runs, about 2 h here (popgym needs `pip install popgym`).
# noisy: POPGym's NoisyPositionOnlyCartPoleEasy, 20 runs, about 20 min.
# acrobot_repeat: experiment=acrobot and random play with its repeat, 20 runs, about 3 min; acrobot_choose20: its choice.
# cartpole_choose / acrobot_choose / popgym_choose / khepera_choose: the runs on seeds >= 100 that chose the settings
# (README, "How the defaults were chosen"); no report is copied for them.  acrobot_choose10 /
# khepera_choose10: the same on seeds 100-109, after the time-limit bootstrap (README, "Time limits");
# popgym_choose10: windowed mfec on seeds 100-109 with its refreshed units (README, "Units that follow the stream").
# IBRL / IBRL_REPORT / SWEEP / JOBS override the commands, the sweep folder and the parallelism.
# Every setting was chosen on seeds >= 100 (README.md).
set -euo pipefail
IBRL=${IBRL:-.venv/bin/ibrl}
IBRL_REPORT=${IBRL_REPORT:-.venv/bin/ibrl-report}
SWEEP=${SWEEP:-multirun/continuous}
JOBS=${JOBS:-2}
OUT=docs/results/continuous
COMMON=(hydra/launcher=joblib hydra.launcher.n_jobs="$JOBS" train.progress=false
        train.log_interval=0 output.checkpoint=false output.plots=false)
ENVS=("$@")
[[ ${#ENVS[@]} -eq 0 ]] && ENVS=(cartpole khepera highway popgym acrobot)  # the choices run only when named

# env | the env's overrides (the issue's bare command for CartPole, plus the budget)
declare -A ENV_ARGS=(
  [cartpole]="env=gym env.id=CartPole-v1 arbiter=none train.steps=20000 train.eval_interval=2500"
  [khepera]="env=khepera_continuous"
  [highway]="env=gym env.id=highway_env:highway-fast-v0 arbiter=none train.steps=600 train.eval_interval=300 eval.episodes=5"
  # memory (README, "Memory"): POPGym needs `pip install popgym`
  # experiment=position_cartpole is env=gym env.id=popgym:popgym-PositionOnlyCartPoleEasy-v0 arbiter=none
  # train.steps=100000 train.eval_interval=25000 (the form the first runs used: the same config)
  [popgym]="experiment=position_cartpole"
  [acrobot]="env=gym env.id=Acrobot-v1 arbiter=none train.steps=20000 train.eval_interval=5000"
  [cartpole_choose]="env=gym env.id=CartPole-v1 arbiter=none train.steps=20000 train.eval_interval=5000"
  [acrobot_choose]="env=gym env.id=Acrobot-v1 arbiter=none train.steps=20000 train.eval_interval=5000"
  [popgym_choose]="experiment=position_cartpole"
  [popgym_choose10]="experiment=position_cartpole"
  [khepera_choose]="env=khepera_continuous"
  [acrobot_choose10]="env=gym env.id=Acrobot-v1 arbiter=none train.steps=20000 train.eval_interval=5000"
  [khepera_choose10]="env=khepera_continuous"
  [noisy]="experiment=position_cartpole env.id=popgym:popgym-NoisyPositionOnlyCartPoleEasy-v0"
  # Acrobot-v1 with a decision held for n env steps (README, "Acrobot-v1: a decision held for four steps"):
  # the choice on seeds 110-129 (each variant sets its repeat and budget) and the preset on seeds 0-9
  [acrobot_choose20]="env=gym env.id=Acrobot-v1 arbiter=none"
  [acrobot_repeat]="experiment=acrobot"
)
# env | its seeds (default: the reported ones, 0-9)
declare -A SEEDS=(
  [cartpole_choose]="range(100,110)"
  [acrobot_choose]="range(100,105)"
  [popgym_choose]="range(100,105)"
  [popgym_choose10]="range(100,110)"
  [khepera_choose]="range(100,105)"
  [acrobot_choose10]="range(100,110)"
  [khepera_choose10]="range(100,110)"
  [acrobot_choose20]="range(110,130)"
)
# env | the figures of metrics.json that ibrl-report tabulates
declare -A METRICS=(
  [cartpole]="eval_return_mean eval_return_best wall_seconds"
  [khepera]="final_distance_mm_mean min_distance_mm_mean starts_reached eval_return_mean wall_seconds"
  [highway]="eval_return_mean eval_episode_length_mean eval_collisions wall_seconds"
  [popgym]="eval_return_mean wall_seconds"
  [acrobot]="eval_return_mean wall_seconds"
  [noisy]="eval_return_mean wall_seconds"
  [acrobot_repeat]="eval_return_mean eval_episode_length_mean wall_seconds"
)
# env | name | agent overrides (one multirun each; the name is the sweep subfolder)
VARIANTS=(
  "cartpole|mfec|agent=mfec"
  "cartpole|kernel|agent=kernel"
  "cartpole|tabular_q_bins|agent=tabular_q agent.obs_bins=8"
  "cartpole|wnnm_bins|agent=wnnm agent.obs_bins=8 metric.global_features=[2,3]"
  "cartpole|nsm_bins|agent=nsm agent.obs_bins=8"
  "cartpole|random|agent=random"
  "khepera|kernel|agent=kernel"
  "khepera|mfec|agent=mfec"
  "khepera|tabular_q_bins|agent=tabular_q agent.obs_bins=4"
  "khepera|wnnm_bins|agent=wnnm agent.obs_bins=4"
  "khepera|nsm_bins|agent=nsm agent.obs_bins=4"
  "khepera|random|agent=random"
  "khepera|wnnm_bins_novelty|agent=wnnm agent.obs_bins=4 policy=novelty"
  # the experiment preset: wnnm on 4 bins, novelty (beta 0.5) and replay (3 sweeps, gamma 0.8), chosen on seeds 100-109
  "khepera|khepera_continuous|experiment=khepera_continuous"
  # highway-env runs ~10 steps/s here (a shared 2-core machine): no binned nsm
  "highway|mfec|agent=mfec"
  "highway|kernel|agent=kernel"
  "highway|tabular_q_bins|agent=tabular_q agent.obs_bins=4"
  "highway|wnnm_bins|agent=wnnm agent.obs_bins=4 metric.global_features=[2,3]"
  "highway|random|agent=random"
  # memory: windows, running scales and returns along the chain
  "cartpole|window_kernel|agent=window_kernel"
  "cartpole|mfec_w2|agent=mfec agent.window=2"
  "cartpole|kernel_wnnm|agent=kernel update=wnnm update.gamma=0.99"
  "popgym|mfec_w2|agent=mfec_window"
  "popgym|window_kernel|agent=window_kernel"
  "popgym|mfec|agent=mfec"
  "popgym|kernel|agent=kernel"
  "popgym|random|agent=random"
  "popgym|nsm_bins|agent=nsm agent.obs_bins=8"
  "popgym|tabular_q_bins|agent=tabular_q agent.obs_bins=8"
  "acrobot|kernel|agent=kernel"
  "acrobot|mfec|agent=mfec"
  "noisy|mfec_window|agent=mfec_window"
  "noisy|random|agent=random"
  # the choices (seeds >= 100): the kernel preset against one change at a time on CartPole-v1
  "cartpole_choose|kernel|agent=kernel"
  "cartpole_choose|kernel_no_action_match|agent=kernel metric.match_action=false"
  "cartpole_choose|kernel_max_seen|agent=kernel agent.estimator.fallback=max_seen"
  "cartpole_choose|kernel_eps005|agent=kernel policy.epsilon=0.05"
  "cartpole_choose|kernel_eps02|agent=kernel policy.epsilon=0.2"
  "cartpole_choose|kernel_bw075|agent=kernel metric.bandwidth=0.75"
  "cartpole_choose|kernel_k11|agent=kernel agent.selector.k=11"
  # Acrobot-v1: kernel and mfec variants (the README's kernel rows and mfec epsilon 0.2 ran seeds 100-102 only)
  "acrobot_choose|kernel|agent=kernel"
  "acrobot_choose|kernel_max_seen|agent=kernel agent.estimator.fallback=max_seen"
  "acrobot_choose|kernel_n20|agent=kernel update=nstep update.n=20"
  "acrobot_choose|kernel_n20_max_seen|agent=kernel update=nstep update.n=20 agent.estimator.fallback=max_seen"
  "acrobot_choose|mfec|agent=mfec"
  "acrobot_choose|mfec_robust|agent=mfec agent.obs_scale=robust"
  "acrobot_choose|mfec_eps01|agent=mfec agent.epsilon=0.1"
  "acrobot_choose|mfec_eps02|agent=mfec agent.epsilon=0.2"
  # window_rbf's shrinking reach (shrink="auto", the default) against the fixed one (the README ran seeds 100-104)
  "cartpole_choose|window_kernel|agent=window_kernel"
  "cartpole_choose|window_kernel_fixed_reach|agent=window_kernel metric.shrink=0.0"
  # the Khepera room, continuous: which agent reaches a start (the issue's target)
  "khepera_choose|wnnm_bins_novelty|agent=wnnm agent.obs_bins=4 policy=novelty"
  "khepera_choose|wnnm_bins|agent=wnnm agent.obs_bins=4"
  "khepera_choose|mfec|agent=mfec"
  "khepera_choose|mfec_robust|agent=mfec agent.obs_scale=robust"
  "khepera_choose|mfec_window|agent=mfec_window"
  "khepera_choose|kernel_novelty|agent=kernel policy=novelty"
  # PositionOnlyCartPoleEasy: the window of windowed MFEC
  "popgym_choose|mfec_w2|agent=mfec_window"
  "popgym_choose|mfec_w3|agent=mfec_window agent.window=3"
  "popgym_choose|mfec_w2_k11|agent=mfec_window agent.k=11"
  # after the time-limit bootstrap (mfec truncation=bootstrap, mc/nstep bootstrap=observed), seeds 100-109
  "acrobot_choose10|mfec|agent=mfec"
  "acrobot_choose10|mfec_terminal|agent=mfec agent.truncation=terminal"
  "acrobot_choose10|mfec_eps01|agent=mfec agent.epsilon=0.1"
  "acrobot_choose10|mfec_k5|agent=mfec agent.k=5"
  "cartpole_choose|kernel_k41|agent=kernel agent.selector.k=41"
  # units that follow the stream (README, "Units that follow the stream"): windowed mfec's tables re-keyed at
  # each refresh of its scale (agent.scale_refresh=doubling, the default since) on seeds 100-109, the kernel
  # preset's units frozen after the warm-up (the README ran seeds 100-104); the new kernel preset itself is
  # cartpole_choose|kernel (seeds 100-109) and acrobot_choose|kernel (seeds 100-104)
  "popgym_choose10|mfec_w2|agent=mfec_window"
  "cartpole_choose|kernel_frozen_units|agent=kernel metric.scale_refresh=frozen"
  # Acrobot-v1 after the units (the README ran held exploration on seeds 100-104)
  "acrobot_choose10|mfec_window|agent=mfec_window"
  "acrobot_choose|mfec_hold4|agent=mfec agent.explore_hold=4"
  "khepera_choose10|wnnm_bins_novelty|agent=wnnm agent.obs_bins=4 policy=novelty"
  "khepera_choose10|wnnm_bins_novelty_replay|agent=wnnm agent.obs_bins=4 policy=novelty policy.beta=0.5 update=wnnm_replay update.sweeps=3 update.gamma=0.8"
  # Acrobot-v1, seeds 110-129: 20,000 env steps as 20000/n decisions of n env steps (the README's table; its
  # annealed-rate rows ran the reverted option of commit e6e3d23, and its kernel row seeds 110-119 only)
  "acrobot_choose20|mfec_r4_eps01|env.action_repeat=4 train.steps=5000 train.eval_interval=1250 agent=mfec agent.epsilon=0.1"
  "acrobot_choose20|mfec_window_r4|env.action_repeat=4 train.steps=5000 train.eval_interval=1250 agent=mfec_window agent.epsilon=0.2 agent.k=31"
  "acrobot_choose20|mfec_r4_eps02|env.action_repeat=4 train.steps=5000 train.eval_interval=1250 agent=mfec agent.epsilon=0.2 agent.k=31"
  "acrobot_choose20|mfec_r4|env.action_repeat=4 train.steps=5000 train.eval_interval=1250 agent=mfec"
  "acrobot_choose20|mfec_r2_eps02|env.action_repeat=2 train.steps=10000 train.eval_interval=2500 agent=mfec agent.epsilon=0.2 agent.k=31"
  "acrobot_choose20|mfec_r4_hold2|env.action_repeat=4 train.steps=5000 train.eval_interval=1250 agent=mfec agent.epsilon=0.2 agent.explore_hold=2 agent.k=31"
  "acrobot_choose20|mfec_r8_eps02|env.action_repeat=8 train.steps=2500 train.eval_interval=625 agent=mfec agent.epsilon=0.2 agent.k=31"
  "acrobot_choose20|mfec_window_held|train.steps=20000 train.eval_interval=5000 agent=mfec_window agent.epsilon=0.2 agent.explore_hold=4 agent.k=31"
  "acrobot_choose20|mfec_window_held_cap3000|train.steps=20000 train.eval_interval=5000 agent=mfec_window agent.epsilon=0.2 agent.explore_hold=4 agent.k=31 agent.capacity=3000"
  "acrobot_choose20|mfec_eps01|train.steps=20000 train.eval_interval=5000 agent=mfec agent.epsilon=0.1"
  "acrobot_choose20|kernel_r4|env.action_repeat=4 train.steps=5000 train.eval_interval=1250 agent=kernel"
  "acrobot_repeat|mfec_acrobot|agent=mfec_acrobot"
  "acrobot_repeat|random|agent=random"
)

for env in "${ENVS[@]}"; do
  read -r -a env_args <<< "${ENV_ARGS[$env]}"
  for variant in "${VARIANTS[@]}"; do
    [[ ${variant%%|*} == "$env" ]] || continue
    rest=${variant#*|}
    name=${rest%%|*}
    read -r -a overrides <<< "${rest#*|}"
    "$IBRL" -m "${env_args[@]}" "${overrides[@]}" "seed=${SEEDS[$env]:-range(10)}" "${COMMON[@]}" \
      hydra.sweep.dir="$SWEEP/$env/$name" > /dev/null
  done
  [[ -n ${METRICS[$env]:-} ]] || continue  # a choice: tables.py reads it, no report is copied
  "$IBRL_REPORT" "$SWEEP/$env" --ignore seed hydra.launcher.n_jobs --metrics ${METRICS[$env]} > /dev/null
  cp "$SWEEP/$env"/learning_curves_*.png "$OUT/$env.png"
  cp "$SWEEP/$env/report.csv" "$OUT/$env.csv"
done
