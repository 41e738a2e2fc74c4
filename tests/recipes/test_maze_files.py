"""The maze files of recipes/mazes/ and the experiment that runs them (issue 42 item 2, docs/mazes.md).

Every file loads for the slow point (speed 0.2) and for the ant, has one goal reachable from its
start, and the new mazes have the shortest path and episode budget that docs/mazes.md gives them
(hand-derived for two of them); configs/new_mazes.toml runs each with the slow spiral's rows' flags.
"""

from __future__ import annotations

import collections
import os
import tomllib

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hacx_envs  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MAZES = os.path.join(ROOT, "recipes", "mazes")
FILES = sorted(f for f in os.listdir(MAZES) if f.endswith(".txt"))
# Files the ant refuses, and why: small_maze's 1.5 m cells leave no start region 1 m (ant.CLEARANCE)
# from every wall (docs/envs.md: the ant needs S and G cells wider than 2 m).
POINT_ONLY = {"small_maze.txt": "narrower than twice the robot's clearance 1 m"}
# docs/mazes.md's table: moves between the S and G cells' centres (4-connected), the cell (m), the
# default max_actions of the point at 0.2 m per action and of the ant (make_task: 5x the actions
# of the walker's own shortest path, which cuts corners: shorter than moves x cell).
NEW = {
    "tree_maze.txt": (60, 3.0, 3729, 4040),
    "d4rl_antmaze_large.txt": (14, 4.0, 1232, 1274),
    "detour_rooms.txt": (54, 3.0, 2935, 2950),
}
STEPS = {"R": (0, 1), "L": (0, -1), "U": (-1, 0), "D": (1, 0)}  # row 0 is the top


def _text(name: str) -> str:
    with open(os.path.join(MAZES, name)) as f:
        return f.read()


def _rows(name: str) -> list[str]:
    """The grid's rows: the lines after the ``key: value`` headers (a row has no ':')."""
    return [line.rstrip() for line in _text(name).splitlines() if line.strip() and ":" not in line]


def _cells(rows: list[str], mark: str) -> list[tuple[int, int]]:
    return [(r, c) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch == mark]


def _moves_from(rows: list[str], start: tuple[int, int]) -> dict[tuple[int, int], int]:
    """4-connected BFS over the free cells: moves from ``start`` to every reachable cell."""
    dist, queue = {start: 0}, collections.deque([start])
    while queue:
        r, c = queue.popleft()
        for dr, dc in STEPS.values():
            v = (r + dr, c + dc)
            if rows[v[0]][v[1]] != "#" and v not in dist:  # the border is walls
                dist[v] = dist[(r, c)] + 1
                queue.append(v)
    return dist


def test_the_new_mazes_are_committed():
    assert set(NEW) <= set(FILES), FILES


@pytest.mark.parametrize("name", FILES)
def test_every_maze_file_loads_for_the_slow_point_and_the_ant(name):
    text = _text(name)
    env = hacx_envs.make_task("point", text, speed=0.2, random=0)
    layout = env.task.layout
    assert layout.name == name.removesuffix(".txt")  # its name: header
    step = env.reset()
    xy = step.observation["state"][:2]
    assert layout.start.contains(xy) and layout.is_free(xy, margin=0.35)  # the ball starts clear of the walls
    assert env.step(np.zeros(env.action_spec().shape)).reward is not None
    if name in POINT_ONLY:
        with pytest.raises(ValueError, match=POINT_ONLY[name]):
            hacx_envs.make_task("ant", text, random=0)
        return
    ant = hacx_envs.make_task("ant", text, random=0)
    ant.reset()
    assert ant.task.hierarchy_spec.max_actions > 0


@pytest.mark.parametrize("name", FILES)
def test_every_maze_has_one_goal_reachable_from_its_start_and_no_sealed_cells(name):
    rows = _rows(name)
    starts, goals = _cells(rows, "S"), _cells(rows, "G")
    assert starts and goals
    dist = _moves_from(rows, starts[0])
    free = [(r, c) for r, row in enumerate(rows) for c, ch in enumerate(row) if ch != "#"]
    assert sorted(dist) == sorted(free)  # every free cell is reachable: no part of the maze is sealed off
    goal_parts = _moves_from([row.replace(".", "#").replace("S", "#") for row in rows], goals[0])
    assert sorted(goal_parts) == sorted(goals)  # one goal: the G cells are one connected block


@pytest.mark.parametrize("name", sorted(NEW))
def test_shortest_path_and_budget_are_those_of_docs(name):
    moves, cell, point_actions, ant_actions = NEW[name]
    rows = _rows(name)
    [start], [goal] = _cells(rows, "S"), _cells(rows, "G")  # one cell each
    assert _moves_from(rows, start)[goal] == moves
    point = hacx_envs.make_task("point", _text(name), speed=0.2, random=0)
    assert point.task.layout.walls.size and float(_text(name).split("cell:")[1].split()[0]) == cell
    assert point.task.hierarchy_spec.max_actions == point_actions
    assert hacx_envs.make_task("ant", _text(name), random=0).task.hierarchy_spec.max_actions == ant_actions
    # the walker's path (corners cut) is shorter than the cells' centre line, and the budget 5x it
    assert point_actions * 0.2 / 5 < moves * cell + 2 * np.sqrt(2) * cell


def _walk(rows: list[str], start: tuple[int, int], route: str) -> tuple[int, int]:
    r, c = start
    for move in route:
        r, c = r + STEPS[move][0], c + STEPS[move][1]
        assert rows[r][c] != "#", (route, r, c)
    return r, c


def test_d4rl_large_shortest_path_by_hand():
    # S (row 7, col 1) to G (row 1, col 9): 6 rows up and 8 columns right, so no path has fewer
    # than 14 moves, and this one (right 3, up 2, right 2, up 2, right 2, up 2, right 1) has 14:
    # 14 cells x 4 m = 56 m (D4RL's antmaze-large: start and goal 40 m apart in a straight line).
    rows = _rows("d4rl_antmaze_large.txt")
    [start], [goal] = _cells(rows, "S"), _cells(rows, "G")
    route = "RRRUURRUURRUUR"
    assert len(route) == abs(goal[0] - start[0]) + abs(goal[1] - start[1]) == 14
    assert _walk(rows, start, route) == goal


def test_detour_rooms_shortest_path_by_hand():
    # The S and G cells are side by side across the 3 m wall between the bottom rooms (6 m apart,
    # centre to centre); the only way is through the other three doorways: (row 8, col 1) into the
    # top-left room, (row 1, col 8) into the top-right one, (row 8, col 15) into the bottom-right
    # one. Each leg crosses an open room: its Manhattan distance, 13 + 14 + 14 + 13 = 54 moves = 162 m.
    rows = _rows("detour_rooms.txt")
    [start], [goal] = _cells(rows, "S"), _cells(rows, "G")
    assert start[0] == goal[0] and goal[1] - start[1] == 2 and rows[start[0]][start[1] + 1] == "#"
    stops = [start, (8, 1), (1, 8), (8, 15), goal]
    legs = [abs(a[0] - b[0]) + abs(a[1] - b[1]) for a, b in zip(stops, stops[1:])]
    assert legs == [13, 14, 14, 13]
    assert _moves_from(rows, start)[goal] == sum(legs) == 54
    for r, c in stops[1:-1]:  # each doorway is on every path: shut, the goal is out of reach
        shut = [row[:c] + "#" + row[c + 1:] if i == r else row for i, row in enumerate(rows)]
        assert goal not in _moves_from(shut, start), (r, c)


def test_docs_table_has_the_numbers():
    with open(os.path.join(ROOT, "docs", "mazes.md")) as f:
        lines = f.read().splitlines()
    for name, (moves, cell, point_actions, ant_actions) in NEW.items():
        head = f"| `{name.removesuffix('.txt')}` | `recipes/mazes/{name}` |"  # the first table's row
        [row] = [line for line in lines if line.startswith(head)]
        for value in (f"{moves} x {cell:g} m = {moves * cell:g} m", f"{point_actions:,}", f"{ant_actions:,}"):
            assert value in row, (name, value, row)


def _spec(path: str) -> dict:
    with open(os.path.join(ROOT, path), "rb") as f:
        return tomllib.load(f)


def test_new_mazes_config_runs_each_maze_with_the_slow_spirals_rows():
    spiral, grids = _spec("configs/slow_spiral_ablation.toml"), _spec("configs/new_mazes.toml")
    assert spiral["hac"]["flags"] == spiral["paper_hacx"]["flags"]  # the six shared settings, one list
    shared, returns = spiral["hac"]["flags"], spiral["full"]["flags"]
    assert "--episodes" in shared and shared[shared.index("--episodes") + 1] == "1000"
    seen = collections.defaultdict(set)
    for name, grid in grids.items():
        assert grid["tasks"] == ["point/maze"] and grid["seeds"] == [0, 1, 2], name
        flags = list(grid["flags"])
        i = flags.index("--layout")
        layout = flags[i + 1]
        del flags[i : i + 2]
        # relative to the repository's root (the sweep's trials run in its working directory)
        assert layout.startswith("recipes/mazes/") and os.path.isfile(os.path.join(ROOT, layout)), layout
        maze = os.path.basename(layout)
        if flags == returns:
            assert grid["methods"] == ["hacx"] and grid["group"] == f"slow_point_{maze[:-4]}_returns", name
            seen[maze].add("returns")
        else:
            assert flags == shared and grid["methods"] == ["hac", "hacx"], name
            assert grid["group"] == f"slow_point_{maze[:-4]}", name
            seen[maze].add("shared")
    assert dict(seen) == {m: {"shared", "returns"} for m in NEW}
    assert len({g["group"] for g in grids.values()}) == len(grids)


def test_the_sweep_plans_the_new_mazes(tmp_path):
    from hacx_torchrl.tools.sweep import parse

    _, trials = parse(["--spec", os.path.join(ROOT, "configs", "new_mazes.toml"), "--out", str(tmp_path)])
    assert len(trials) == len(NEW) * 3 * 3  # HAC, the paper's HACx and the return method, 3 seeds each
