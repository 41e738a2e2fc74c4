"""Geometry of the wall layouts (pure numpy)."""

import re

import numpy as np
import pytest
from envs_helpers import USER_GRID

from hacx_envs import layouts


def _rasterise(boxes: np.ndarray, n_rows: int, n_cols: int, cell: float) -> np.ndarray:
    """Wall mask of a grid centred on the origin, from boxes (row 0 at the top)."""
    xs = (np.arange(n_cols) - (n_cols - 1) / 2) * cell
    ys = ((n_rows - 1) / 2 - np.arange(n_rows)) * cell
    x, y = np.meshgrid(xs, ys)
    wall = np.zeros((n_rows, n_cols), bool)
    for cx, cy, hx, hy in boxes:
        wall |= (np.abs(x - cx) < hx) & (np.abs(y - cy) < hy)
    return wall


@pytest.mark.parametrize(
    "rows",
    [layouts.SPIRAL_ROWS, ("###", "#.#", "###"), ("#..#", "####", ".#..", ".##.")],
)
def test_merged_boxes_cover_exactly_the_wall_cells(rows):
    boxes = layouts.boxes_from_grid(rows, cell=2.0)
    expected = np.array([[ch == "#" for ch in r] for r in rows])
    assert np.array_equal(_rasterise(boxes, len(rows), len(rows[0]), 2.0), expected)
    # Every box is whole cells and no two boxes overlap: their areas add up to the wall area.
    assert np.isclose(np.sum(4 * boxes[:, 2] * boxes[:, 3]), expected.sum() * 4.0)


def test_spiral_is_merged_into_few_boxes():
    assert len(layouts.spiral_maze().walls) <= 20  # 160 wall cells


def test_spiral_corridor_path_is_at_least_300m():
    maze = layouts.spiral_maze()
    grid = layouts.occupancy_grid(maze, cell=layouts.SPIRAL_CELL)
    # The occupancy grid at the maze's cell size is its text grid (outer ring excluded).
    expected = np.array([[ch == "." for ch in r[1:-1]] for r in layouts.SPIRAL_ROWS[1:-1]])[::-1]
    assert np.array_equal(grid.free, expected)
    path = layouts.shortest_path(grid, maze.start.low, maze.goal.high)
    moves = len(path) - 1
    assert moves * layouts.SPIRAL_CELL >= 300.0
    assert np.isclose(layouts.path_length(path), moves * layouts.SPIRAL_CELL)
    # Goal at the bottom-right corner (the paper's figure), start at the centre.
    assert np.all(maze.start.contains(np.zeros(2)))
    assert maze.goal.low[0] > 15 and maze.goal.high[1] < -15


def test_open_field_size_and_distance():
    field = layouts.open_field()
    side = 2 * field.half_size
    assert side >= 407.0 and side**2 >= 300 * 23.5**2
    assert field.start.distance_to(field.goal) >= 300.0
    assert np.all(field.goal.high <= field.half_size - 5.0)  # inside the walls with margin


def test_four_rooms_matches_hac_geometry():
    rooms = layouts.four_rooms()
    assert rooms.half_size == 8.0 and len(rooms.walls) == 10
    for s in (1.0, -1.0):
        # 3 m doorways at |coord| in [3.5, 6.5] in each arm of the centre cross ...
        for d in (3.6, 5.0, 6.4):
            assert rooms.is_free([0.0, s * d]) and rooms.is_free([s * d, 0.0])
        # ... and walls elsewhere on the cross.
        for d in (0.0, 2.0, 3.4, 6.6, 7.5):
            assert not rooms.is_free([0.0, s * d]) and not rooms.is_free([s * d, 0.0])
    # Start in the bottom-left room, goal in the top-right room.
    assert np.all(rooms.start.high < -0.5) and np.all(rooms.goal.low > 0.5)


@pytest.mark.parametrize("name", sorted(layouts.LAYOUTS))
def test_start_and_goal_regions_are_free(name):
    layout = layouts.LAYOUTS[name]()
    random = np.random.RandomState(0)
    for _ in range(200):
        goal = layout.sample_goal(random)
        start = layout.sample_start(random, goal)
        assert layout.is_free(goal, margin=1.0) and layout.is_free(start, margin=1.0)
        assert np.linalg.norm(start - goal) > layout.min_distance


def test_reacher_hac_defaults_and_small_variant():
    cage = layouts.reacher()
    assert cage.half_size == 11.75 and cage.min_distance == 8.0
    assert np.allclose(np.sort(np.abs(cage.walls[:, :2]).max(axis=1)), 12.0)
    assert np.allclose(cage.start.high, 9.5) and np.allclose(cage.goal.low, -9.5)
    small = layouts.reacher(half_width=3.0, sample_range=2.0, min_distance=1.0)
    assert small.half_size == 3.0 and np.allclose(small.start.high, 2.0)
    with pytest.raises(ValueError):
        layouts.reacher(half_width=3.0, sample_range=4.0)
    with pytest.raises(ValueError):
        layouts.reacher(sample_range=2.0, min_distance=6.0)


def test_occupancy_grid_indexing():
    rooms = layouts.four_rooms()
    grid = layouts.occupancy_grid(rooms, cell=0.5, margin=0.0)
    assert grid.free.shape == (32, 32)
    assert grid.extent == (-8.0, 8.0, -8.0, 8.0)
    iy, ix = grid.index([-5.2, 3.9])
    assert np.allclose(grid.center(iy, ix), [-5.25, 3.75])
    assert not grid.free[grid.index([0.0, 0.0])] and grid.free[grid.index([-5.0, -5.0])]
    inflated = layouts.occupancy_grid(rooms, cell=0.5, margin=0.5)
    assert inflated.free.sum() < grid.free.sum()
    with pytest.raises(ValueError, match="unreachable"):
        blocked = layouts.OccupancyGrid(np.eye(4, dtype=bool), np.zeros(2), 1.0)
        layouts.shortest_path(blocked, [0.5, 0.5], [3.5, 3.5])


def test_path_distances_follow_free_cells_around_walls():
    # 3 x 3 grid of 1 m cells, the middle column blocked except its top cell:
    #   row 2:  .  .  .
    #   row 1:  .  #  .
    #   row 0:  S  #  .     S = start (0.5, 0.5)
    free = np.ones((3, 3), bool)
    free[0, 1] = free[1, 1] = False
    grid = layouts.OccupancyGrid(free, np.zeros(2), 1.0)
    d = layouts.path_distances(grid, [0.5, 0.5])
    expected = np.array([[0, np.inf, 6], [1, np.inf, 5], [2, 3, 4]], dtype=float)
    assert np.array_equal(d, expected)  # (0, 2) is 2 m away in a straight line, 6 m along the path
    with pytest.raises(ValueError, match="not free"):
        layouts.path_distances(grid, [1.5, 0.5])


def test_corridor_cells_are_the_free_cells_reachable_from_the_start_with_their_path_distance():
    layout = layouts.spiral_maze()
    centres, along = layouts.corridor_cells(layout, cell=0.5)
    grid = layouts.occupancy_grid(layout, cell=0.5)
    dist = layouts.path_distances(grid, (layout.start.low + layout.start.high) / 2)
    assert centres.shape == (np.isfinite(dist).sum(), 2) and along.shape == (len(centres),)
    assert layout.is_free(centres).all()
    idx = [grid.index(c) for c in centres]
    assert np.array_equal(along, [dist[i] for i in idx]) and len(set(idx)) == len(idx)
    start = grid.index((layout.start.low + layout.start.high) / 2)
    assert along[idx.index(start)] == 0.0
    # along the spiral's corridor the far end is much further than in a straight line
    far = np.argmax(along)
    assert along[far] > 3 * np.linalg.norm(centres[far] - (layout.start.low + layout.start.high) / 2)


def test_random_rooms_draw_every_ordered_room_pair_and_never_one_room():
    layout = layouts.four_rooms(rooms="random")
    random = np.random.RandomState(0)
    counts = np.zeros((4, 4), int)
    for _ in range(2400):
        goal = layout.sample_goal(random)
        start = layout.sample_start(random, goal)
        g, s = layout.room_of(goal), layout.room_of(start)
        assert g >= 0 and s >= 0, (goal, start)  # inside HAC's [3, 6.5]^2 room regions
        counts[g, s] += 1
    assert np.all(np.diag(counts) == 0)
    off = counts[~np.eye(4, dtype=bool)]
    # 12 ordered pairs, each with probability 1/4 * 1/3: 200 expected, binomial std ~13.5
    assert off.min() > 140 and off.max() < 260, counts
    # HAC's regions: |x|, |y| in [3, 6.5], one room per quadrant
    for room, signs in zip(layout.rooms, [(1, 1), (-1, 1), (-1, -1), (1, -1)]):
        assert np.allclose(np.abs(room.low) + np.abs(room.high), 9.5)
        assert np.allclose(np.sign(room.low + room.high), signs)


def test_diagonal_rooms_is_the_default_and_unchanged():
    default, diagonal = layouts.four_rooms(), layouts.four_rooms(rooms="diagonal")
    assert default.rooms == () and diagonal.rooms == ()
    a, b = np.random.RandomState(3), np.random.RandomState(3)
    for _ in range(50):
        goal = default.sample_goal(a)
        assert np.array_equal(goal, diagonal.sample_goal(b))
        assert np.array_equal(default.sample_start(a, goal), diagonal.sample_start(b, goal))
        assert default.goal.contains(goal)
    assert np.allclose(default.start.low, -5.5) and np.allclose(default.goal.high, 5.5)


def test_four_rooms_refuses_an_unknown_task():
    with pytest.raises(ValueError, match=r"rooms must be one of \('diagonal', 'random'\)"):
        layouts.four_rooms(rooms="diag")


def test_user_grid_walls_regions_and_square_padding():
    maze = layouts.grid_layout(USER_GRID, clearance=0.5)
    assert maze.name == "user_maze"
    # 6 x 9 cells are padded with wall rows to 9 x 9 (one on top, two below): 18 m square,
    # interior +-7 m (inner faces of the outer ring).
    assert maze.half_size == 7.0
    rows = USER_GRID.splitlines()[2:]
    padded = ["#" * 9] + rows + ["#" * 9] * 2
    expected = np.array([[ch == "#" for ch in r] for r in padded])
    assert np.array_equal(_rasterise(maze.walls, 9, 9, 2.0), expected)
    # S: rows 1-2, columns 1-2 -> x in [-7, -3], y in [-1 + 2 * 2, 5 - 0] = [1, 5]; shrunk by 0.5 m.
    assert np.allclose(maze.start.low, [-6.5, 1.5]) and np.allclose(maze.start.high, [-3.5, 4.5])
    # G: rows 2-3, columns 6-7 -> x in [3, 7], y in [-1, 3].
    assert np.allclose(maze.goal.low, [3.5, -0.5]) and np.allclose(maze.goal.high, [6.5, 2.5])
    assert np.all(maze.is_free(np.array([maze.start.low, maze.start.high, maze.goal.low, maze.goal.high]), 0.5))


def test_grid_rows_and_cell_argument_equal_the_header_form():
    rows = USER_GRID.splitlines()[2:]
    a, b = layouts.grid_layout(rows, 2.0), layouts.grid_layout(USER_GRID)
    assert np.array_equal(a.walls, b.walls) and np.array_equal(a.start.low, b.start.low) and a.name == "grid"


@pytest.mark.parametrize(
    "grid,message",
    [
        ("cell: 1\n#####\n#..G#\n#####", "no start"),
        ("cell: 1\n#####\n#S..#\n#####", "no goal"),
        ("cell: 1\n#####\n#S#G#\n#####", "unreachable"),
        ("cell: 1\n######\n#S.S.#\n#...G#\n######", "one filled rectangle"),
        ("cell: 1\n#####\n#S.G.\n#####", "border"),
        ("cell: 1\n#####\n#S?G#\n#####", "row 1 column 2 is '?'"),
        ("cell: 1\n#####\n#S.G#\n####", "one length"),
        ("#####\n#S.G#\n#####", "no cell size"),
        ("cell: -1\n#####\n#S.G#\n#####", "cell must be > 0"),
        ("cell: wide\n#####\n#S.G#\n#####", "cell must be a number"),
        ("size: 1\n#####\n#S.G#\n#####", "unknown header 'size'"),
        ("cell: 1e9\n#####\n#S.G#\n#####", "the maze spans 5e+09 m; at most 4000 m"),
    ],
)
def test_bad_grids_are_refused_with_one_line(grid, message):
    with pytest.raises(ValueError, match=re.escape(message)) as info:
        layouts.grid_layout(grid)
    assert "\n" not in str(info.value)


def test_grid_cell_twice_and_start_too_small_for_the_clearance():
    with pytest.raises(ValueError, match="cell given twice"):
        layouts.grid_layout("cell: 1\n#####\n#S.G#\n#####", 2.0)
    with pytest.raises(ValueError, match="narrower than twice the robot's clearance 1 m"):
        layouts.grid_layout("cell: 1.5\n#####\n#S.G#\n#####", clearance=1.0)
