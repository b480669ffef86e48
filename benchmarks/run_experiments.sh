#!/usr/bin/env bash
# Run every experiment preset with its full settings and keep the reports under results/.
# Extra flags go to every run, e.g. `bash benchmarks/run_experiments.sh --executor dask --scheduler tcp://HOST:8786`.
# Wall time of each preset is printed and stored beside its report (results/<preset>/wall_time.txt).
set -euo pipefail
cd "$(dirname "$0")/.."
presets=(paper-process-noise paper-mc-ablation paper-candidate-geometry paper-speed paper-measurement-noise
  paper-measurement-noise-real aniso-candidate-geometry frontier-visibility sensitivity-reach sensitivity-offset
  motion-bounce motion-stop-and-go motion-forward-backward motion-curved-bounce multi-robot multi-target)
for p in "${presets[@]}"; do
  start=$(date +%s)
  .venv/bin/mua-nbv experiment --preset "$p" --out "results/$p" "$@"
  end=$(date +%s)
  echo "$p: $((end - start)) s on $(nproc) cores" | tee "results/$p/wall_time.txt"
done
# the map's frontier rule: the paper's boundary rule against the authors' free/occupied rule
start=$(date +%s)
.venv/bin/mua-nbv experiment --preset paper-process-noise --config configs/frontier-rule.toml --out results/frontier-rule "$@"
echo "frontier-rule: $(( $(date +%s) - start )) s on $(nproc) cores" | tee results/frontier-rule/wall_time.txt
# depth-registration: one report per object and trajectory (the preset varies the registration setting).
# DEPTH_REG_ARGS narrows it (e.g. DEPTH_REG_ARGS="--seeds 3"); the committed folders say what they ran.
read -r -a depth_reg_args <<< "${DEPTH_REG_ARGS:-}"
for obj in bunny duck; do
  for traj in cv_random circle wiggle; do
    out="results/depth-registration/$obj-$traj"
    start=$(date +%s)
    .venv/bin/mua-nbv experiment --preset depth-registration --object "$obj" --trajectory "$traj" --out "$out" \
      "${depth_reg_args[@]}" "$@"
    end=$(date +%s)
    echo "depth-registration $obj $traj: $((end - start)) s on $(nproc) cores" | tee "$out/wall_time.txt"
  done
done
