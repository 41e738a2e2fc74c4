"""Print per-level learning diagnostics of a saved run (hacx_torchrl.analysis).

For every level, on a sample of its replay buffer: the share of hindsight-goal rows
that reach their goal and that already meet it at the start state, the actor's share
of actions at a bound, Q over random actions and at the actor's own, and how far the
level's subgoals lie (reached in hindsight and proposed by its actor); in a maze, how many
of the greedy subgoals lie inside a wall or behind one. Then the greedy
bottom level's progress towards subgoals placed around the start, and (``--path-distances``)
how far along the maze the greedy hierarchy reaches goals the run visited. For a maze it
first prints the visited frontier (how far along the corridor the run's visits go).
``--corridor-distances`` prints, per level above 0, whether its greedy subgoals and its critic's
best ones follow a maze's corridor towards goals D m further along it (``analysis.corridor_subgoals``)
and stops. ``--waypoints S...`` runs greedy episodes on the task's goal with the top level's (or
``--waypoint-level``'s) subgoals replaced by waypoints S m apart along the shortest path (S = 0: its
own): can the levels below cross the maze when their goals are reachable?
(``analysis.waypoint_reach``), and stops. ``--experience L...`` does the same with the waypoints
planned over the transitions the run's replay holds (``analysis.ExperienceGraph``: no maze map) L m
ahead, and stops. ``--explore`` (HACx in a maze) prints where pi_e's replay rows end
along the corridor and what share counts as new now and counted when stored (``analysis.explore_rows``), then
pi_e's subgoals and critic along the corridor (``analysis.explore_subgoals``), and stops. ``--rnd-maps`` prints, per RND phase, how the "new"
region sits against the states visited before the phase (``analysis.novelty_coverage``) and stops.
``--subgoal-q R`` prints, per level above 0, its critic over subgoals within R m of the state by their
distance (``analysis.q_by_distance``: does it rate unreachable subgoals below reachable ones?) and, for
CHAC, each level's curiosity bonus on its rows (``analysis.curiosity_bonus``), and stops.

Example:
    python recipes/diagnose.py runs/results/ant_four_rooms/hac/seed_0 --distances 1 2 3
    python recipes/diagnose.py runs/results/slow_point_spiral_maze/hacx/seed_0 --path-distances 10 25 50 100
    python recipes/diagnose.py runs/results/slow_point_open_field/hacx/seed_0 --rnd-maps
    python recipes/diagnose.py runs/results/slow_point_spiral_maze/hacx/seed_0 --corridor-distances 20 80 250
    python recipes/diagnose.py runs/results/slow_point_spiral_maze/hacx/seed_0 --waypoints 0 5 10 20 --trials 2
    python recipes/diagnose.py runs/results/slow_point_spiral_maze/hacx/seed_0 --experience 0 10 20 --trials 2
    python recipes/diagnose.py runs/results/slow_point_spiral_maze/hacx/seed_0 --explore
    python recipes/diagnose.py runs/results/slow_point_spiral_maze/chac/seed_0 --subgoal-q 4
"""

import argparse
import glob
import logging
import os

from hacx_torchrl.cli import OneLineParser

if __name__ == "__main__":
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="a run folder with config.json and checkpoint/ (read, never written)")
    p.add_argument("--samples", type=int, default=4096, help="replay rows per level (default: 4096)")
    p.add_argument("--distances", type=float, nargs="+", default=[1.0, 2.0, 3.0],
                   help="greedy-reach subgoal distances in metres, 4 directions each (default: 1 2 3)")
    p.add_argument("--trials", type=int, default=5, help="resets per greedy-reach subgoal (default: 5)")
    p.add_argument("--path-distances", type=float, nargs="+", default=[],
                   help="test the greedy hierarchy on visited goals this many metres of path from the start")
    p.add_argument("--frontier-only", action="store_true", help="print the visited frontier and stop (no probes)")
    p.add_argument("--goals", type=int, default=3, help="goals per --path-distances entry (default: 3)")
    p.add_argument("--heading-radii", type=float, nargs="+", default=[], metavar="R",
                   help="point walker: how well greedy level 0 heads for a 1.5 m subgoal at rest states R m from the centre")
    p.add_argument("--direction-radii", type=float, nargs="+", default=[], metavar="R",
                   help="the greedy hierarchy towards end goals R m from the start in 8 directions (2 episodes each)")
    p.add_argument("--corridor-distances", type=float, nargs="+", default=[], metavar="D",
                   help="point walker in a maze: each level's subgoals towards goals D m further along the corridor, "
                        "from states every 10 m of it; then stop")
    p.add_argument("--waypoints", type=float, nargs="+", default=[], metavar="S",
                   help="point walker in a maze: --trials greedy episodes per S with the top level's subgoals "
                        "S m apart along the shortest path to the goal (0: its own); then stop")
    p.add_argument("--waypoint-level", type=int, default=None, metavar="L",
                   help="--waypoints: the level (>= 1) whose subgoals the waypoints replace (default: the top)")
    p.add_argument("--experience", type=float, nargs="+", default=[], metavar="L",
                   help="point walker in a maze: as --waypoints, the waypoints L m ahead on the shortest path over "
                        "the transitions of the --graph-buffer level's replay (0: the level's own); then stop")
    p.add_argument("--graph-buffer", type=int, default=None, metavar="B",
                   help="--experience: the level whose replay transitions make the graph (default: the replaced level)")
    p.add_argument("--graph-cell", type=float, default=1.0, metavar="M",
                   help="--experience: the graph's cell size in m (default: 1; keep it below the walls' thickness)")
    p.add_argument("--rnd-maps", action="store_true",
                   help="per RND phase: the new region against the states visited before it (from maps/), then stop")
    p.add_argument("--attempts", type=int, default=0, metavar="N",
                   help="HACx/rnd: N training episodes (nothing learned): do the top level's attempts end in, or pass "
                        "through, states the run's current RND calls new? then stop")
    p.add_argument("--explore", action="store_true",
                   help="HACx in a maze (point walker): where pi_e's rows end along the corridor and how many count as "
                        "new now and when stored, then pi_e's subgoals and critic every 10 m of corridor; then stop")
    p.add_argument("--bootstrap", action="store_true",
                   help="per level and transition type: the critic at the stored action, at the actor's own and at "
                        "the next state's (what the TD target bootstraps from), against the targets; then stop")
    p.add_argument("--search", type=int, nargs="+", metavar="N",
                   help="per level above 0: the critic's best of N uniform candidates in the actor's box against the "
                        "actor's own action, on replay rows; then stop")
    p.add_argument("--subgoal-q", type=float, nargs="+", default=None, metavar="R",
                   help="per level above 0: its critic over subgoals on a grid within R m of the state (one R for all, "
                        "or one per level above 0, e.g. the run's --subgoal-range), by distance in 1 m bins; for CHAC, "
                        "each level's curiosity bonus; then stop")
    p.add_argument("--far", type=float, default=10.0, help="--rnd-maps: distance (m) beyond which a cell counts as far from the visits (default: 10)")
    args = p.parse_args()
    if args.samples < 1 or args.trials < 1 or args.goals < 1:
        p.error(f"--samples, --trials and --goals must be >= 1, got {args.samples}, {args.trials} and {args.goals}")
    if not all(0 <= d < float("inf") for d in args.path_distances):
        p.error(f"--path-distances must be finite numbers >= 0, got {args.path_distances}")
    if not all(0 < d < float("inf") for d in args.corridor_distances):
        p.error(f"--corridor-distances must be finite numbers > 0, got {args.corridor_distances}")
    if not all(0 <= d < float("inf") for d in args.waypoints):
        p.error(f"--waypoints must be finite numbers >= 0, got {args.waypoints}")
    if not all(0 <= d < float("inf") for d in args.experience):
        p.error(f"--experience must be finite numbers >= 0, got {args.experience}")
    if not 0 < args.graph_cell < float("inf"):
        p.error(f"--graph-cell must be a finite number > 0, got {args.graph_cell}")
    if not all(0 < d < float("inf") for d in args.distances):
        p.error(f"--distances must be finite numbers > 0, got {args.distances}")
    if not all(0 < r < float("inf") for r in args.direction_radii):
        p.error(f"--direction-radii must be finite numbers > 0, got {args.direction_radii}")
    if not all(0 <= r < float("inf") for r in args.heading_radii):
        p.error(f"--heading-radii must be finite numbers >= 0, got {args.heading_radii}")
    if args.attempts < 0:
        p.error(f"--attempts must be >= 0, got {args.attempts}")
    if not 0 < args.far < float("inf"):
        p.error(f"--far must be a finite number > 0, got {args.far}")
    if args.subgoal_q is not None and not all(0 < r < float("inf") for r in args.subgoal_q):
        p.error(f"--subgoal-q must be finite numbers > 0, got {args.subgoal_q}")
    if args.search and min(args.search) < 1:
        p.error(f"--search must be ints >= 1, got {args.search}")
    # torch, torchrl, the environments: once the flags are good (--help and bad flags answer at once)
    import numpy as np
    import torch

    from hacx_torchrl.analysis import (ExperienceGraph, actor_saturation, attempt_novelty, bootstrap_rows,
                                       candidate_search, corridor_subgoals, critic_saturation, curiosity_bonus,
                                       direction_reach, experience_reach, explore_rows, explore_subgoals, greedy_reach,
                                       heading_by_position, hindsight_goal_stats, novelty_coverage, path_reach,
                                       q_action_spread, q_by_distance, subgoal_distance, subgoal_walls,
                                       visited_frontier, waypoint_reach)
    from hacx_torchrl.checkpoint import LogError, read_log
    from hacx_torchrl.experiment import open_run

    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # no INFO line per replay storage
    torch.manual_seed(0)
    if os.path.isfile(os.path.join(args.run, "config.json")):  # else open_run says what the folder lacks
        try:  # whole: the run's loader would take a damaged log for an empty one
            read_log(os.path.join(args.run, "log.csv"))
        except LogError as e:
            p.error(f"run: {e}")
    trainer = open_run(p, args.run)  # reads only: the run may still be training
    agent = trainer.agent
    layout = getattr(getattr(trainer.env.base_env, "task", None), "layout", None)
    for flag, given in (("--path-distances", args.path_distances), ("--frontier-only", args.frontier_only),
                        ("--corridor-distances", args.corridor_distances), ("--waypoints", args.waypoints),
                        ("--explore", args.explore)):
        if given and layout is None:
            p.error(f"{flag}: the run's task has no layout (a hacx_envs navigation task)")
    print(f"{args.run}: episode {trainer.episode}")
    if args.bootstrap:
        print(f"per level, {args.samples} replay rows at most: Q at the stored action, at the greedy action, at the next "
              "state's greedy action (rows that bootstrap), and the clipped TD target")
        print("level  type               rows  reward  no bootstrap  Q stored  Q greedy  Q next greedy  target")
        for i, rb in enumerate(trainer.buffers):
            if len(rb) == 0:
                print(f"{i:5d}  empty")
                continue
            for r in bootstrap_rows(agent, i, rb.sample(min(len(rb), args.samples))):
                print(f"{i:5d}  {r['type']:16s}  {r['rows']:6d}  {r['reward']:6.2f}  {r['no_bootstrap']:12.2f}  "
                      f"{r['q_data']:8.2f}  {r['q_greedy']:8.2f}  {r['q_next']:13.2f}  {r['target']:6.2f}")
        raise SystemExit(0)
    if args.search:
        print(f"per level above 0, {args.samples} replay rows at most: the critic's best of N uniform candidates "
              "in the actor's box against the actor's own action")
        print("level      N  beaten  beaten by > 1  Q actor  Q best  |actor - best| median")
        for i, rb in enumerate(trainer.buffers[1:], start=1):
            if len(rb) == 0:
                print(f"{i:5d}  empty")
                continue
            batch = rb.sample(min(len(rb), args.samples))
            for n in args.search:
                r = candidate_search(agent, i, batch, candidates=n)
                print(f"{i:5d}  {n:5d}  {r['beaten']:6.2f}  {r['beaten_by_1']:13.2f}  {r['q_actor']:7.2f}  "
                      f"{r['q_best']:6.2f}  {r['distance']:21.1f}")
        raise SystemExit(0)
    if args.subgoal_q is not None:
        radii = args.subgoal_q * (agent.num_levels - 1) if len(args.subgoal_q) == 1 else args.subgoal_q
        if len(radii) != agent.num_levels - 1:
            p.error(f"--subgoal-q: one R, or one per level above 0 ({agent.num_levels - 1}), got {len(radii)}")
        print(f"per level above 0, {args.samples} replay rows at most: its critic's median Q over subgoals within R m "
              "of the state (a grid), by their distance (m); its best grid point's and its actor's own subgoal's "
              "distance (medians)")
        for i, rb in enumerate(trainer.buffers[1:], start=1):
            if len(rb) == 0:
                print(f"level {i}: empty")
                continue
            r = q_by_distance(agent, i, rb.sample(min(len(rb), args.samples)), radius=radii[i - 1])
            bins = ", ".join(f"[{a:g}, {b:g}) {q:.2f}" for a, b, q in zip(r["edges"], r["edges"][1:], r["q_median"]))
            print(f"level {i}, R = {radii[i - 1]:g} m: {bins}; best {r['best_distance']:.2f} m, actor {r['actor_distance']:.2f} m")
        for i, (rb, cur) in enumerate(zip(trainer.buffers, trainer.curiosity)):
            if cur is not None and not float(cur.err_min) < float(cur.err_max):
                print(f"level {i} curiosity: no learning step yet (no errors seen)")
            elif cur is not None and len(rb):
                c = curiosity_bonus(cur, rb.sample(min(len(rb), args.samples)))
                print(f"level {i} curiosity: bonus mean {c['bonus_mean']:+.3f}, at -1 {c['at_floor']:.2f}, above 0 "
                      f"{c['above_zero']:.2f}; error median {c['err_median']:.3g} in [{c['err_min']:.3g}, {c['err_max']:.3g}]")
        raise SystemExit(0)
    if args.heading_radii:
        if agent.levels[0].action_dim != 2:
            p.error("--heading-radii: needs the point walker (level 0's action is a 2-d force)")
        print("greedy level 0 towards a subgoal 1.5 m away, at rest on the square max(|x|, |y|) = R:")
        for h in heading_by_position(agent, args.heading_radii):
            print(f"  R = {h['radius']:g} m: cos(action, subgoal direction) median {h['cos_median']:+.2f}, "
                  f"share > 0.7: {h['aligned']:.2f}")
    if args.corridor_distances:
        if agent.levels[0].action_dim != 2:
            p.error("--corridor-distances: needs the point walker (states at rest are (x, y, 0, 0))")
        # progress: path distance gained by the subgoal (its nearest corridor cell), median over the states
        print("level  D (m)  states  greedy progress  forward  in a wall  Q greedy  critic's best progress  Q best")
        for i in range(1, agent.num_levels):
            for r in corridor_subgoals(agent, i, layout, args.corridor_distances):
                print(f"{i:5d}  {r['distance']:5g}  {r['states']:6d}  {r['progress']:+15.1f}  {r['forward']:7.2f}  "
                      f"{r['inside']:9.2f}  {r['q_greedy']:8.2f}  {r['best_progress']:+22.1f}  {r['q_best']:6.2f}")
        raise SystemExit(0)
    if args.waypoints:
        if agent.levels[0].action_dim != 2 or agent.num_levels < 2:
            p.error("--waypoints: needs a point-walker hierarchy (states (x, y, vx, vy), 2 or more levels)")
        level = agent.num_levels - 1 if args.waypoint_level is None else args.waypoint_level
        if not 1 <= level < agent.num_levels:
            p.error(f"--waypoint-level must be in [1, {agent.num_levels - 1}] (a subgoal level), got {level}")
        print(f"greedy episodes on the task's goal, level {level}'s subgoals S m apart along the shortest path "
              f"(S = 0: its own), {args.trials} per S:")
        print("    S (m)  success  furthest along (m)      attempts  progress per attempt (m)  actions per attempt")
        for r in waypoint_reach(trainer.collector, layout, args.waypoints, episodes=args.trials, level=level):
            print(f"  {r['spacing']:7g}  {r['success']:7.2f}  {r['furthest']:18.1f}  {r['attempts']:12.1f}  "
                  f"{r['progress']:24.1f}  {r['actions']:19.0f}")
        raise SystemExit(0)
    if args.experience:
        if agent.levels[0].action_dim != 2 or agent.num_levels < 2:
            p.error("--experience: needs a point-walker hierarchy (states (x, y, vx, vy), 2 or more levels)")
        level = agent.num_levels - 1 if args.waypoint_level is None else args.waypoint_level
        source = level if args.graph_buffer is None else args.graph_buffer
        if not 1 <= level < agent.num_levels or not 0 <= source < agent.num_levels:
            p.error(f"--waypoint-level must be in [1, {agent.num_levels - 1}] and --graph-buffer in "
                    f"[0, {agent.num_levels - 1}], got {level} and {source}")
        rows = trainer.buffers[source].storage[: len(trainer.buffers[source])]
        graph = ExperienceGraph(rows["observation"][:, :2].numpy(), rows["next", "observation"][:, :2].numpy(),
                                (layout.goal.low + layout.goal.high) / 2, cell=args.graph_cell)
        start = graph.cell_of((layout.start.low + layout.start.high) / 2)
        print(f"graph over level {source}'s {len(rows)} replay transitions: {len(graph.cells)} cells of "
              f"{args.graph_cell:g} m; the goal's cell {'was' if graph.goal_visited else 'was never'} reached "
              f"(target {np.linalg.norm((graph.cells[graph.target] + 0.5) * args.graph_cell - graph.goal_xy):.1f} m "
              f"from the goal); from the start {graph.distance[start]:.0f} m in {graph.attempts_to_target[start]:.0f} "
              f"stored transitions")
        print(f"greedy episodes on the task's goal, level {level}'s subgoals planned L m ahead (L = 0: its own), "
              f"{args.trials} per L:")
        print("    L (m)  success  closest (m)  furthest along (m)  attempts  progress per attempt (m)  "
              "actions per attempt")
        for r in experience_reach(trainer.collector, layout, graph, args.experience, episodes=args.trials,
                                  level=level):
            print(f"  {r['lookahead']:7g}  {r['success']:7.2f}  {r['closest']:11.1f}  {r['furthest']:18.1f}  "
                  f"{r['attempts']:8.1f}  {r['progress']:24.1f}  {r['actions']:19.0f}")
        raise SystemExit(0)
    if args.explore:
        if trainer.rnd is None or agent.levels[0].action_dim != 2 or agent.num_levels < 2:
            p.error("--explore: needs a HACx point-walker hierarchy (an RND curriculum, states (x, y, vx, vy))")
        if len(layout.walls) <= 4:  # the arena's cage only: no corridor to read pi_e along
            p.error("--explore: the run's arena has no walls inside it; it reads pi_e along a maze's corridor")
        n = len(trainer.explore_buffer)
        print(f"pi_e's buffer ({n} rows): its hindsight-action rows by where they end, judged by the current RND "
              f"(phase {trainer.rnd.phase}) and by the reward stored with them (nan: not stored):")
        print("  along (m)    rows  new now  new when stored")
        for r in (explore_rows(trainer.explore_buffer.storage[:n], trainer.rnd.is_new, layout) if n else []):
            print(f"  {r['start']:9g}  {r['rows']:6d}  {r['current_new']:7.3f}  {r['stored_new']:15.3f}")
        print("pi_e from states at rest every 10 m of corridor (progress: path gained by the subgoal; Q: attempts "
              "to a new state, negated):")
        print("  along (m)  progress  in a wall  Q greedy  critic's best progress  Q best  Q median (box)")
        for r in explore_subgoals(agent, layout):
            print(f"  {r['along']:9.1f}  {r['progress']:+8.1f}  {r['inside']:9.0f}  {r['q_greedy']:8.2f}  "
                  f"{r['best_progress']:+22.1f}  {r['q_best']:6.2f}  {r['q_median']:14.2f}")
        raise SystemExit(0)
    if args.attempts:
        if trainer.rnd is None:
            p.error("--attempts: the run has no RND curriculum (methods hacx and rnd have one)")
        print(f"top-level attempts of {args.attempts} training episodes, judged by the current RND (phase {trainer.rnd.phase}):")
        for driver, a in attempt_novelty(trainer.collector, trainer.rnd.is_new, episodes=args.attempts).items():
            print(f"  {driver}: {a['attempts']} attempts; end new {a['end_new']:.3f}, through new {a['through_new']:.3f}, "
                  f"new share of their states {a['new_steps']:.3f}; median displacement {a['displacement']:.1f} m "
                  f"in {a['actions']:.0f} actions")
        raise SystemExit(0)
    if args.rnd_maps:
        files = sorted(glob.glob(os.path.join(args.run, "maps", "phase_*.npz")), key=lambda f: int(f.split("_")[-1][:-4]))
        if not files:
            p.error(f"--rnd-maps: {args.run} has no maps/phase_<k>.npz (not an RND run, or no phase ended yet)")
        # phase k's goal map comes from the update on everything visited in phases < k
        print(f"phase  episode  visited cells before  new share  known unvisited  their distance to a visit "
              f"median / p90 / max (m, max {args.far:g})  new share beyond {args.far:g} m")
        before = None
        for f in files:
            with np.load(f, allow_pickle=False) as z:
                goal_map, visits, res, ep = z["goal_map"], z["visits"] > 0, float(z["resolution"]), int(z["episode"])
            if before is not None:
                c = novelty_coverage(goal_map, before, res, far=args.far)
                print(f"{int(f.split('_')[-1][:-4]):5d}  {ep:7d}  {int(before.sum()):20d}  {c['new_share']:9.3f}  "
                      f"{c['known_unvisited']:15d}  {c['known_dist_median']:6.1f} / {c['known_dist_p90']:5.1f} / "
                      f"{c['known_dist_max']:5.1f}{'':28s}{c['new_share_far']:.3f}")
            before = visits if before is None else before | visits
        raise SystemExit(0)

    def visited(points):
        return trainer.visits[trainer.map_cells(points)] > 0

    if layout is not None:
        f = visited_frontier(layout, visited)
        print(f"visited frontier: {f['max']:.0f} m of path from the start at most, {f['quantile']:.0f} m at the "
              f"95th percentile ({f['cells']} visited 0.5 m cells)")
    if args.frontier_only:
        raise SystemExit(0)
    # Q over uniform random actions (mean; std over the actions) and at the actor's own action (greedy);
    # subgoal distance (m): where the level below got (hindsight-action rows) / the actor's own subgoals
    # critic saturated: share of rows whose pre-sigmoid output is beyond +-8 (no gradient), and its median
    print("level  rows      HG share  HG reached  HG met at start  actor at bound  Q random  Q std over actions  "
          "Q greedy  critic saturated (z median)  subgoal distance achieved / greedy (p90)")
    walls = []
    for i, rb in enumerate(trainer.buffers):
        if len(rb) == 0:
            print(f"{i:5d}  empty")
            continue
        batch = rb.sample(min(len(rb), args.samples))
        hg = hindsight_goal_stats(agent, i, batch)
        q = q_action_spread(agent, i, batch)
        sat = critic_saturation(agent, i, batch)
        sub = "-" if i == 0 else "{achieved:.2f} / {greedy:.2f} ({greedy_p90:.2f})".format(
            **subgoal_distance(agent, i, batch))
        print(f"{i:5d}  {len(rb):8d}  {hg['hindsight_goal_share']:8.2f}  {hg['reached_share']:10.2f}  "
              f"{hg['met_at_start_share']:15.2f}  {actor_saturation(agent, i, batch):14.2f}  {q['q_mean']:8.2f}  "
              f"{q['q_action_std']:18.3f}  {q['q_greedy']:8.2f}  {sat['saturated']:16.2f} ({sat['z_median']:7.1f})  {sub}")
        if layout is not None and i > 0:
            w = subgoal_walls(agent, i, batch, layout)
            walls.append(f"level {i}: inside a wall {w['inside']:.2f}, behind one {w['blocked']:.2f}")
    if walls:
        print("greedy subgoals that a straight attempt cannot reach (share of the rows):")
        print("\n".join(f"  {w}" for w in walls))
    print("greedy level 0 towards a subgoal at distance d (mean over 4 directions and trials):")
    for d in args.distances:
        res = greedy_reach(trainer.env, agent, [(d, 0), (-d, 0), (0, d), (0, -d)], trials=args.trials)
        progress = sum(r["progress"] for r in res) / len(res)
        reached = sum(r["reached"] for r in res) / len(res)
        print(f"  d = {d:g} m: progress {progress:.2f} m, reached {reached:.2f}")
    for radius in args.direction_radii:
        print(f"greedy hierarchy (test mode) towards end goals {radius:g} m from the start:")
        centre = (0.0, 0.0) if layout is None else (layout.start.low + layout.start.high) / 2
        for r in direction_reach(trainer.collector, radius, start=centre):
            print(f"  {r['angle']:5.0f} deg: success {r['success']:.2f}, closest {r['closest_distance']:.1f} m")
    if args.path_distances:
        print("greedy hierarchy (test mode) towards visited goals at a path distance d from the start:")
        for r in path_reach(trainer.collector, layout, args.path_distances, goals=args.goals, allowed=visited):
            if r["goals"]:
                print(f"  d = {r['distance']:g} m: success {r['success']:.2f}, closest {r['closest_distance']:.1f} m "
                      f"({r['goals']} goals)")
            else:
                print(f"  d = {r['distance']:g} m: no visited goal there")
