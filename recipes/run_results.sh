#!/usr/bin/env bash
# The runs behind docs/results.md. Re-running continues every unfinished run from its
# checkpoint (--resume) and skips finished ones, so it can span several sessions.
#   bash recipes/run_results.sh point   # point twins: 4 methods x 3 seeds, every domain (TASKS=, METHODS= for some)
#   bash recipes/run_results.sh ant-hac # ant four rooms, HAC (4 levels), 1,000 episodes
#   bash recipes/run_results.sh ant-hacx
#   SEEDS="0 1" bash recipes/run_results.sh ant3-hac  # 3 levels (HAC's published ant configuration)
#   bash recipes/run_results.sh ant3-hacx
#   bash recipes/run_results.sh ant2-hac  # 2 levels, H = 27 (HAC's official four-rooms configuration)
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
  ant-hac|ant-hacx)
    method=${1#ant-}
    run "runs/results/ant_four_rooms/${method}/seed_0" recipes/four_rooms.py --walker ant --method "$method" \
      --seed 0 --episodes 1000 --eval-every 100 --test-episodes 50 --checkpoint-every 25 ;;
  ant3-hac|ant3-hacx)
    method=${1#ant3-}
    for seed in ${SEEDS:-0}; do
      run "runs/results/ant_four_rooms_3_levels/${method}/seed_${seed}" recipes/four_rooms.py --walker ant \
        --method "$method" --levels 3 --seed "$seed" --episodes 1000 --eval-every 100 --test-episodes 50 \
        --checkpoint-every 25
    done ;;
  ant2-hac|ant2-hacx)  # HAC's official ant four-rooms configuration: 2 levels, H = 27
    method=${1#ant2-}
    for seed in ${SEEDS:-0}; do
      run "runs/results/ant_four_rooms_2_levels/${method}/seed_${seed}" recipes/four_rooms.py --walker ant \
        --method "$method" --levels 2 --horizon 27 --seed "$seed" --episodes 1000 --eval-every 100 \
        --test-episodes 50 --checkpoint-every 25
    done ;;
  *) echo "usage: $0 {point|ant-hac|ant-hacx|ant2-hac|ant2-hacx|ant3-hac|ant3-hacx}" >&2; exit 2 ;;
esac
