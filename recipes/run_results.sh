#!/usr/bin/env bash
# The runs behind docs/results.md. Re-running continues every unfinished run from its
# checkpoint (--resume) and skips finished ones, so it can span several sessions.
#   bash recipes/run_results.sh point   # point twins: 4 methods x 3 seeds, every domain (TASKS=, METHODS= for some)
#   bash recipes/run_results.sh ant-hac # ant four rooms, HAC (4 levels), 1,000 episodes
#   bash recipes/run_results.sh ant-hacx
#   SEEDS="0 1" bash recipes/run_results.sh ant3-hac  # 3 levels (HAC's published ant configuration)
#   bash recipes/run_results.sh ant3-hacx
#   bash recipes/run_results.sh ant2-hac  # 2 levels, H = 27 (HAC's official four-rooms configuration)
#   bash recipes/run_results.sh ant3-2019-hac   # 3 levels, HAC's 2019 exploration settings (noise 0.1,
#   bash recipes/run_results.sh ant3-2019-hacx  #   random 0.2, no pre-training): the ones that learn
#   bash recipes/run_results.sh reacher3-2019-hac  # ant reacher, 3 levels, HAC 2019 settings, 500 episodes
set -u
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
export OMP_NUM_THREADS=1

run() {  # run OUT ARGS...: start, or resume, a run
  local out=$1; shift
  local flag=""
  [ -f "$out/config.json" ] && flag="--resume"
  "$PY" "$@" --out "$out" $flag --no-progress
}

HAC2019=(--noise 0.1 --random-action-prob 0.2 --pretrain 0)  # HAC's settings behind its 3-level ant curves

ant_four_rooms() {  # ant_four_rooms GROUP METHOD LEVELS H [FLAGS...]: ant four rooms, 1,000 episodes, seeds $SEEDS (0)
  local group=$1 method=$2 levels=$3 horizon=$4 seed
  shift 4
  for seed in ${SEEDS:-0}; do
    run "runs/results/${group}/${method}/seed_${seed}" recipes/four_rooms.py --walker ant --method "$method" \
      --levels "$levels" --horizon "$horizon" --seed "$seed" --episodes 1000 --eval-every 100 \
      --test-episodes 50 --checkpoint-every 25 "$@"
  done
}

case "${1:-point}" in
  point)
    for task in ${TASKS:-four_rooms spiral_maze reacher open_field}; do
      for method in ${METHODS:-hacx hac rnd chac}; do
        for seed in 0 1 2; do
          run "runs/results/point_${task}/${method}/seed_${seed}" recipes/${task}.py --walker point \
            --method "$method" --seed "$seed" --episodes 150 --batch-size 256 --eval-every 25 --test-episodes 50 \
            --checkpoint-every 25
        done
      done
    done ;;
  ant-hac|ant-hacx) ant_four_rooms ant_four_rooms "${1#ant-}" 4 10 ;;  # the paper's 4 levels
  ant3-hac|ant3-hacx) ant_four_rooms ant_four_rooms_3_levels "${1#ant3-}" 3 10 ;;  # HAC's published 3 levels
  ant2-hac|ant2-hacx) ant_four_rooms ant_four_rooms_2_levels "${1#ant2-}" 2 27 ;;  # HAC's official 2 levels
  ant3-2019-hac|ant3-2019-hacx) ant_four_rooms ant_four_rooms_3_levels_hac2019 "${1#ant3-2019-}" 3 10 "${HAC2019[@]}" ;;
  reacher3-2019-hac|reacher3-2019-hacx)
    for seed in ${SEEDS:-0}; do
      run "runs/results/ant_reacher_3_levels_hac2019/${1#reacher3-2019-}/seed_${seed}" recipes/reacher.py --walker ant \
        --method "${1#reacher3-2019-}" --levels 3 --seed "$seed" --episodes 500 --eval-every 100 --test-episodes 50 \
        --checkpoint-every 25 "${HAC2019[@]}"
    done ;;
  *) echo "usage: $0 {point|ant-hac|ant-hacx|ant2-hac|ant2-hacx|ant3-hac|ant3-hacx|ant3-2019-hac|ant3-2019-hacx|reacher3-2019-hac|reacher3-2019-hacx}" >&2
     exit 2 ;;
esac
