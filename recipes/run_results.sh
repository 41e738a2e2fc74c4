#!/usr/bin/env bash
# The runs behind docs/results.md: each case is a grid of recipes/sweeps/results.toml, run by
# recipes/sweep.py (Ray; a trial per core). Re-running continues every unfinished run from its
# checkpoint and skips finished ones, so it can span several sessions.
#   bash recipes/run_results.sh all     # every grid at once (the paper's grid; best on a cluster: ADDRESS=auto)
#   bash recipes/run_results.sh point   # point twins: 4 methods x 3 seeds, every domain (TASKS=, METHODS= for some)
#   bash recipes/run_results.sh ant-hac # ant four rooms (the paper's diagonal task), HAC, 3 levels, 2,000 episodes
#   SEEDS="0 1 2" bash recipes/run_results.sh ant-hacx
#   bash recipes/run_results.sh ant4-hac  # the paper's 4 levels, HAC's final settings, 1,000 episodes
#   bash recipes/run_results.sh slow-spiral3  # slow point spiral: 3 levels (also slow-spiral3-u50), 4 levels: slow-spiral4
#                                             #   (also slow-spiral4-u50, slow-spiral4-upd200)
#   bash recipes/run_results.sh slow-spiral   # issue 15's comparison: 4 methods x 5 seeds x 1,000 episodes (also slow-open)
#   bash recipes/run_results.sh slow-spiral-linear  # HACx with --explore-critic linear, 5 seeds, the same settings
#   bash recipes/run_results.sh slow-spiral-norandom  # the same, without HAC's uniform random actions (--random-action-prob 0)
#   bash recipes/run_results.sh slow-open-bounds  # the slow open field with --input-scale bounds (HAC, HACx)
#   bash recipes/run_results.sh slow-open-relative  # the slow open field with --goal-input relative (HAC, HACx)
#   bash recipes/run_results.sh slow-open-relative-state  # ... and --input-scale state
#   bash recipes/run_results.sh slow-open-relative-upper  # ... and --input-scale upper
#   bash recipes/run_results.sh slow-open-relative-upper-linear  # ... and HACx's --explore-critic linear
#   bash recipes/run_results.sh slow-open-relative-upper-stored  # ... or HACx's --explore-reward stored
#   bash recipes/run_results.sh slow-open-relative-levels-stored  # relative, --input-scale levels, stored reward
#   bash recipes/run_results.sh slow-open-relative-levels-stored-noise  # ... with noise in units of each level's reach
#   bash recipes/run_results.sh slow-open-stored  # the open field's defaults, HACx's --explore-reward stored
#   bash recipes/run_results.sh slow-open-range  # relative, levels, stored, subgoals around the state (--subgoal-range)
#   bash recipes/run_results.sh slow-open-range-chac  # CHAC and flat RND beside them (issue 15 item 2), same folder
#   bash recipes/run_results.sh slow-open-range-rnd
#   bash recipes/run_results.sh slow-spiral-range  # the same on the slow-point spiral maze
#   bash recipes/run_results.sh slow-spiral-range-top20  # ... with the top level's box at 20 m
#   bash recipes/run_results.sh slow-spiral-range-penalty  # ... box 450, --penalty-goals also-subgoal
#   bash recipes/run_results.sh slow-spiral-range-penalty-h40  # ... and --top-horizon 40
#   bash recipes/run_results.sh slow-spiral-range-top10-h50  # ... top box 10 m, --top-horizon 50
#   bash recipes/run_results.sh slow-spiral-h40-current  # penalty-h40 with pi_e's reward judged now (and HAC's pair)
#   bash recipes/run_results.sh slow-spiral-h40-chac  # CHAC and flat RND beside them (issue 15 item 2), same folder
#   bash recipes/run_results.sh slow-spiral-h40-rnd
#   bash recipes/run_results.sh slow-spiral-h40-return  # slow-spiral-h40-current, HACx with pi_e's return step (--explore-return 20)
#   bash recipes/run_results.sh slow-spiral-h40-return10  # ... with the return's subgoals 10 m ahead
#   bash recipes/run_results.sh slow-spiral-h40-goal-return  # ... and pi_g's episodes routed to the visited goal
#                                                            #   (--goal-return on --return-shrink on --return-patience 2500)
#   bash recipes/run_results.sh slow-spiral-h40-route-imitation  # ... and pi_g's top actor imitating those routes
#   bash recipes/run_results.sh slow-spiral-h40-route-reached  # ... only the proposals the levels below reached
#   bash recipes/run_results.sh slow-spiral-h40-route-w100  # ... with the imitation's weight at 100
#   SEEDS="3 4" bash recipes/run_results.sh ant3-sat-hacx  # ant four rooms, 3 levels, --preact-l2 and --target-margin
#   bash recipes/run_results.sh slow-open-h40-current  # HAC at the spiral's base flags on the open field
#   bash recipes/run_results.sh slow-open-route-w100   # the spiral's HACx (W = 100, reached rows) there
#   bash recipes/run_results.sh slow-open-range-top40  # slow-open-range with the top level's box at 40 m
#   SEEDS="0 1" bash recipes/run_results.sh ant3-hac  # 3 levels (HAC's published ant configuration)
#   bash recipes/run_results.sh ant3-hacx
#   bash recipes/run_results.sh ant-spiral  # ant spiral maze, HAC and HACx, 4 levels, 1,000 episodes, the defaults
#   bash recipes/run_results.sh ant2-hac  # 2 levels, H = 27 (HAC's official four-rooms configuration)
#   bash recipes/run_results.sh ant3-2019-hac   # 3 levels, HAC's 2019 exploration settings (noise 0.1,
#   bash recipes/run_results.sh ant3-2019-hacx  #   random 0.2, no pre-training): the ones that learn
#   bash recipes/run_results.sh reacher3-2019-hac  # ant reacher, 3 levels, HAC 2019 settings, 500 episodes
#   SEEDS="0 1" bash recipes/run_results.sh random3-hac  # HAC's random four rooms, 3 levels, HAC 2019 settings
# Extra arguments go to recipes/sweep.py (e.g. --num-cpus 4, --dry-run); ADDRESS= joins a Ray cluster.
set -u
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
export OMP_NUM_THREADS=1
OUT=${OUT:-runs/results}

case_=${1:-point}
[ $# -gt 0 ] && shift
args=()
case "$case_" in
  all) ;;
  point)
    args=(--grids point)
    [ -n "${TASKS:-}" ] && args+=(--tasks $(for t in $TASKS; do echo "point/$t"; done))
    [ -n "${METHODS:-}" ] && args+=(--methods $METHODS) ;;
  ant-hac|ant-hacx) args=(--grids ant_four_rooms --methods "${case_#ant-}") ;;  # the diagonal task, 3 levels
  ant4-hac|ant4-hacx) args=(--grids ant_four_rooms_4_levels --methods "${case_#ant4-}") ;;  # the paper's 4 levels
  slow-spiral3) args=(--grids slow_point_spiral_maze_3_levels_400ep) ;;
  slow-spiral3-u50) args=(--grids slow_point_spiral_maze_3_levels_400ep_rnd_update_50) ;;
  slow-spiral4) args=(--grids slow_point_spiral_maze_4_levels_300ep) ;;
  slow-spiral4-u50) args=(--grids slow_point_spiral_maze_4_levels_300ep_rnd_update_50) ;;
  slow-spiral4-upd200) args=(--grids slow_point_spiral_maze_4_levels_300ep_updates_200) ;;
  slow-spiral-linear) args=(--grids slow_point_spiral_maze_explore_critic_linear) ;;  # pi_e's linear critic
  slow-spiral-norandom) args=(--grids slow_point_spiral_maze_no_random_actions) ;;  # Gaussian noise only (the paper's), linear pi_e critic
  slow-open-bounds) args=(--grids slow_point_open_field_input_scale_bounds) ;;  # the open field, --input-scale bounds
  slow-open-relative) args=(--grids slow_point_open_field_goal_input_relative) ;;  # the open field, --goal-input relative
  slow-open-relative-state) args=(--grids slow_point_open_field_relative_state_scale) ;;  # ... and --input-scale state
  slow-open-relative-upper) args=(--grids slow_point_open_field_relative_upper_scale) ;;  # ... and --input-scale upper
  slow-open-relative-upper-linear) args=(--grids slow_point_open_field_relative_upper_scale_explore_linear) ;;  # ... and pi_e linear
  slow-open-relative-levels-stored) args=(--grids slow_point_open_field_relative_levels_scale_explore_stored) ;;
  slow-open-relative-levels-stored-noise) args=(--grids slow_point_open_field_relative_levels_scale_explore_stored_noise_reach) ;;
  slow-open-range) args=(--grids slow_point_open_field_relative_levels_scale_explore_stored_subgoal_range) ;;
  slow-open-range-chac) args=(--grids slow_point_open_field_subgoal_range_chac) ;;  # CHAC beside slow-open-range's runs
  slow-open-range-rnd) args=(--grids slow_point_open_field_subgoal_range_flat_rnd) ;;  # flat RND beside them
  slow-open-h40-current) args=(--grids slow_point_open_field_relative_levels_scale_subgoal_range_penalty_subgoal_h40_current) ;;  # HAC at the spiral's base flags
  slow-open-route-w100) args=(--grids slow_point_open_field_h40_current_explore_return_10_goal_return_imitation_reached_w100) ;;  # the spiral's HACx
  slow-open-range-top40) args=(--grids slow_point_open_field_relative_levels_scale_explore_stored_subgoal_range_top40) ;;
  slow-spiral-range) args=(--grids slow_point_spiral_maze_relative_levels_scale_explore_stored_subgoal_range) ;;
  slow-spiral-range-top20) args=(--grids slow_point_spiral_maze_relative_levels_scale_explore_stored_subgoal_range_top20) ;;
  slow-spiral-range-top10-h50) args=(--grids slow_point_spiral_maze_relative_levels_scale_explore_stored_subgoal_range_top10_h50) ;;
  slow-spiral-range-penalty) args=(--grids slow_point_spiral_maze_relative_levels_scale_explore_stored_subgoal_range_penalty_subgoal) ;;
  slow-spiral-range-penalty-h40) args=(--grids slow_point_spiral_maze_relative_levels_scale_explore_stored_subgoal_range_penalty_subgoal_h40) ;;
  slow-spiral-h40-current) args=(--grids slow_point_spiral_maze_relative_levels_scale_subgoal_range_penalty_subgoal_h40_current) ;;
  slow-spiral-h40-chac) args=(--grids slow_point_spiral_maze_h40_current_chac) ;;  # CHAC at HAC's h40 flags, same folder
  slow-spiral-h40-rnd) args=(--grids slow_point_spiral_maze_h40_current_flat_rnd) ;;  # flat RND at the flags that apply to 1 level
  slow-spiral-h40-return) args=(--grids slow_point_spiral_maze_h40_current_explore_return) ;;  # + --explore-return 20
  slow-spiral-h40-return10) args=(--grids slow_point_spiral_maze_h40_current_explore_return_10) ;;  # + --explore-return 10
  slow-spiral-h40-goal-return) args=(--grids slow_point_spiral_maze_h40_current_explore_return_10_goal_return) ;;  # + --goal-return on
  slow-spiral-h40-route-imitation) args=(--grids slow_point_spiral_maze_h40_current_explore_return_10_goal_return_imitation) ;;  # + --route-imitation 1
  slow-spiral-h40-route-reached) args=(--grids slow_point_spiral_maze_h40_current_explore_return_10_goal_return_imitation_reached) ;;  # + --route-rows reached
  slow-spiral-h40-route-w100) args=(--grids slow_point_spiral_maze_h40_current_explore_return_10_goal_return_imitation_reached_w100) ;;  # ... at W = 100
  slow-open-stored) args=(--grids slow_point_open_field_explore_stored) ;;  # defaults, stored pi_e reward
  slow-open-relative-upper-stored) args=(--grids slow_point_open_field_relative_upper_scale_explore_stored) ;;  # ... or stored reward
  slow-spiral|slow-open) args=(--grids "slow_point_$([ "$case_" = slow-spiral ] && echo spiral_maze || echo open_field)") ;;
  ant3-hac|ant3-hacx) args=(--grids ant_four_rooms_3_levels --methods "${case_#ant3-}") ;;  # HAC's published 3 levels
  ant3-sat-hac|ant3-sat-hacx) args=(--grids ant_four_rooms_preact_margin --methods "${case_#ant3-sat-}") ;;  # + saturation penalties
  ant-spiral) args=(--grids ant_spiral_maze) ;;
  ant2-hac|ant2-hacx) args=(--grids ant_four_rooms_2_levels --methods "${case_#ant2-}") ;;  # HAC's official 2 levels
  ant3-2019-hac|ant3-2019-hacx) args=(--grids ant_four_rooms_3_levels_hac2019 --methods "${case_#ant3-2019-}") ;;
  reacher3-2019-hac|reacher3-2019-hacx) args=(--grids ant_reacher_3_levels_hac2019 --methods "${case_#reacher3-2019-}") ;;
  reacher3-2019-ahead-hac) args=(--grids ant_reacher_3_levels_hac2019_collect_ahead) ;;  # + --collect ahead (issue 12)
  random3-hac|random3-hacx) args=(--grids ant_four_rooms_random_3_levels --methods "${case_#random3-}") ;;  # HAC's random rooms
  *) echo "usage: $0 {all|point|ant-hac|ant-hacx|ant4-hac|ant4-hacx|slow-spiral3|slow-spiral3-u50|slow-spiral4|slow-spiral4-u50|slow-spiral4-upd200|slow-spiral|slow-spiral-linear|slow-spiral-norandom|slow-open|slow-open-bounds|slow-open-relative|slow-open-relative-state|slow-open-relative-upper|slow-open-relative-upper-linear|slow-open-relative-upper-stored|slow-open-stored|slow-open-relative-levels-stored|slow-open-relative-levels-stored-noise|slow-open-range|slow-open-range-chac|slow-open-range-rnd|slow-open-range-top40|slow-open-h40-current|slow-open-route-w100|slow-spiral-range|slow-spiral-range-top20|slow-spiral-range-penalty|slow-spiral-range-penalty-h40|slow-spiral-h40-current|slow-spiral-h40-chac|slow-spiral-h40-rnd|slow-spiral-h40-return|slow-spiral-h40-return10|slow-spiral-h40-goal-return|slow-spiral-h40-route-imitation|slow-spiral-h40-route-reached|slow-spiral-h40-route-w100|slow-spiral-range-top10-h50|ant-spiral|ant2-hac|ant2-hacx|ant3-hac|ant3-hacx|ant3-sat-hac|ant3-sat-hacx|ant3-2019-hac|ant3-2019-hacx|reacher3-2019-hac|reacher3-2019-hacx|reacher3-2019-ahead-hac|random3-hac|random3-hacx} [sweep flags]" >&2
     exit 2 ;;
esac
[ "$case_" != point ] && [ -n "${SEEDS:-}" ] && args+=(--seeds $SEEDS)
[ -n "${ADDRESS:-}" ] && args+=(--address "$ADDRESS")
exec "$PY" recipes/sweep.py --spec recipes/sweeps/results.toml --out "$OUT" "${args[@]}" "$@"
