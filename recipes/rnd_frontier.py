"""Does the RND curriculum keep the rarely visited frontier "new"? A stalled-visitation model, no RL.

HACx's exploration policy is rewarded only for reaching states RND calls new. If each
end-of-phase update fits every visited state, including the few visits at the edge of the
visited set, the new region starts just *beyond* everything ever reached, and pi_e is
rewarded only for going further than any earlier episode: a stalled frontier then stays
stalled. This script measures that without any learning agent: on a layout's free cells
(``--layout``), each phase records ``--points`` visits whose density decays with the
corridor (BFS) distance d from the start, ``exp(-d / --decay)``, up to a frontier that
advances ``--advance`` m per phase from ``--frontier`` to ``--frontier-max`` (then stalls),
and runs one :class:`~hacx_torchrl.RNDCurriculum` update. After each phase it prints the
share of "new" cells in the well-visited core (d < frontier - 10 m) and in the fringe (the
last 10 m before the frontier): a curriculum that pulls pi_e outward keeps the fringe new
and the core known. docs/results.md ("The RND curriculum's frontier") reports it.

Example:
    python recipes/rnd_frontier.py --update-steps 500 50 --phases 20
"""

import argparse
import itertools

import numpy as np
import torch

from hacx_envs import layouts
from hacx_torchrl import RNDCurriculum
from hacx_torchrl import defaults as D

LAYOUTS = {"spiral_maze": layouts.spiral_maze, "four_rooms": layouts.four_rooms, "open_field": layouts.open_field}
FRINGE = 10.0  # m of corridor before the frontier that count as the fringe
CELL = 0.5  # m: the corridor cells the visits are drawn from


def measure(layout, *, update_steps, epsilon, phases, points, decay, frontier, advance, frontier_max, seed):
    """One curriculum on the visitation model; a row per phase."""
    centres, d = layouts.corridor_cells(layout, cell=CELL)
    rng = np.random.default_rng(seed)
    rnd = RNDCurriculum(input_low=layout.low, input_high=layout.high, update_steps=update_steps, epsilon=epsilon,
                        seed=seed)
    grid_points = torch.as_tensor(centres, dtype=torch.float32)
    rows = []
    for phase in range(phases):
        edge = min(frontier_max, frontier + advance * phase)
        weight = np.where(d <= edge, np.exp(-d / decay), 0.0)
        idx = rng.choice(len(d), points, p=weight / weight.sum())
        visits = centres[idx] + rng.uniform(-CELL / 2, CELL / 2, (points, 2))
        rnd.record(torch.as_tensor(visits, dtype=torch.float32))
        rnd.update()
        new = rnd.is_new(grid_points).numpy()
        core, fringe = d < edge - FRINGE, (d >= edge - FRINGE) & (d <= edge)
        rows.append({"update_steps": update_steps, "epsilon": epsilon, "phase": phase + 1, "frontier_m": edge,
                     "new_core": float(new[core].mean()), "new_fringe": float(new[fringe].mean()),
                     "new_visits": rnd.last_metrics["frac_new_after"]})
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--layout", choices=list(LAYOUTS), default="spiral_maze")
    p.add_argument("--update-steps", type=int, nargs="+", default=[D.RND_UPDATE_STEPS, 50],
                   help=f"end-of-phase Adam steps to compare (default: {D.RND_UPDATE_STEPS} 50)")
    p.add_argument("--epsilon", type=float, nargs="+", default=[D.RND_EPSILON], help="novelty thresholds to compare")
    p.add_argument("--phases", type=int, default=20)
    p.add_argument("--points", type=int, default=20_000, help="visits recorded per phase (20 episodes of 1,000 actions)")
    p.add_argument("--decay", type=float, default=15.0, help="m of corridor over which visit density falls by e")
    p.add_argument("--frontier", type=float, default=30.0, help="m of corridor reached in phase 1")
    p.add_argument("--advance", type=float, default=3.0, help="m the frontier moves per phase")
    p.add_argument("--frontier-max", type=float, default=78.0, help="where the frontier stalls (m)")
    p.add_argument("--every", type=int, default=3, help="print every n-th phase (and the last)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if min(args.update_steps) < 1 or args.phases < 1 or args.points < 1 or args.every < 1 or args.seed < 0:
        p.error("--update-steps, --phases, --points and --every must be >= 1, --seed >= 0")
    if not all(np.isfinite(x) and x > 0 for x in (*args.epsilon, args.decay, args.frontier, args.frontier_max)) or \
            not (np.isfinite(args.advance) and args.advance >= 0):
        p.error("--epsilon, --decay, --frontier and --frontier-max must be numbers > 0, --advance >= 0")
    torch.set_num_threads(1)
    layout = LAYOUTS[args.layout]()
    print("update_steps epsilon phase frontier_m new_core new_fringe new_visits")
    for steps, eps in itertools.product(args.update_steps, args.epsilon):
        rows = measure(layout, update_steps=steps, epsilon=eps, phases=args.phases, points=args.points,
                       decay=args.decay, frontier=args.frontier, advance=args.advance,
                       frontier_max=args.frontier_max, seed=args.seed)
        for r in rows[args.every - 1 :: args.every] + ([rows[-1]] if len(rows) % args.every else []):
            print(f"{r['update_steps']:12d} {r['epsilon']:7g} {r['phase']:5d} {r['frontier_m']:10.0f} "
                  f"{r['new_core']:8.2f} {r['new_fringe']:10.2f} {r['new_visits']:10.3f}")


if __name__ == "__main__":
    main()
