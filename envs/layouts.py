"""Wall layouts shared by the ant and point domains (pure numpy, no MuJoCo).

A :class:`Layout` is a square arena centred on the origin: merged wall boxes, the
free interior (between the inner faces of the outer walls), and the regions start
and goal positions are drawn from. Wall boxes are ``(cx, cy, hx, hy)`` rows: centre
and half-sizes in x and y; the height is :attr:`Layout.wall_half_height`.

Static wall geoms cost collision time in MuJoCo even without contact, so grid
layouts are merged into as few boxes as possible (:func:`boxes_from_grid`).

All numbers are documented in ``docs/envs.md``, which says which are HAC's and which
are this project's choices.
"""

from __future__ import annotations

import collections
import dataclasses
from typing import Callable, Sequence

import numpy as np

__all__ = [
    "Region",
    "Layout",
    "OccupancyGrid",
    "boxes_from_grid",
    "grid_layout",
    "GRID_CHARS",
    "occupancy_grid",
    "shortest_path",
    "path_length",
    "four_rooms",
    "FOUR_ROOMS_TASKS",
    "open_field",
    "spiral_maze",
    "reacher",
    "LAYOUTS",
    "SPIRAL_ROWS",
    "SPIRAL_CELL",
]


@dataclasses.dataclass(frozen=True, eq=False)
class Region:
    """An axis-aligned box of (x, y) positions, sampled uniformly."""

    low: np.ndarray
    high: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "low", np.asarray(self.low, dtype=np.float64).reshape(2))
        object.__setattr__(self, "high", np.asarray(self.high, dtype=np.float64).reshape(2))
        if np.any(self.low > self.high):
            raise ValueError(f"Region: low must be <= high, got {self.low}, {self.high}")

    def sample(self, random: np.random.RandomState) -> np.ndarray:
        return random.uniform(self.low, self.high)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy)
        return np.all((xy >= self.low) & (xy <= self.high), axis=-1)

    def distance_to(self, other: "Region") -> float:
        """Smallest Euclidean distance between a point of ``self`` and one of ``other``."""
        gap = np.maximum(0.0, np.maximum(self.low - other.high, other.low - self.high))
        return float(np.linalg.norm(gap))


@dataclasses.dataclass(frozen=True, eq=False)
class Layout:
    """A square arena: interior ``[-half_size, half_size]^2``, walls, start and goal regions.

    ``min_distance`` > 0 makes :meth:`sample_start` resample the start until its
    distance to the goal exceeds it (HAC's reacher rule; the goal is drawn first).

    ``rooms`` (HAC's four-rooms task): when given, the goal is drawn in a uniformly
    chosen room and the start in a uniformly chosen *other* room; ``start`` and
    ``goal`` are then the bounding box of the rooms (for plots and distances).
    """

    name: str
    walls: np.ndarray
    half_size: float
    start: Region
    goal: Region
    min_distance: float = 0.0
    wall_half_height: float = 0.5
    rooms: tuple[Region, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "walls", np.asarray(self.walls, dtype=np.float64).reshape(-1, 4))
        object.__setattr__(self, "rooms", tuple(self.rooms))
        if len(self.rooms) == 1:
            raise ValueError("Layout: rooms needs at least two regions (start and goal rooms differ)")

    @property
    def low(self) -> np.ndarray:
        """Lower corner of the free interior (inner wall faces)."""
        return np.full(2, -self.half_size)

    @property
    def high(self) -> np.ndarray:
        return np.full(2, self.half_size)

    @property
    def outer_half_size(self) -> float:
        """Half-size of the square that contains every wall (for floor and cameras)."""
        if len(self.walls) == 0:
            return float(self.half_size)
        return float(np.max(np.abs(self.walls[:, :2]) + self.walls[:, 2:]))

    def room_of(self, xy: np.ndarray) -> int:
        """Index of the first room containing ``xy``, or -1 (no rooms, or outside every room)."""
        return next((i for i, room in enumerate(self.rooms) if room.contains(xy)), -1)

    def sample_goal(self, random: np.random.RandomState) -> np.ndarray:
        if self.rooms:
            return self.rooms[random.randint(len(self.rooms))].sample(random)
        return self.goal.sample(random)

    def sample_start(self, random: np.random.RandomState, goal: np.ndarray) -> np.ndarray:
        if self.rooms:  # HAC: a uniformly chosen room other than the goal's
            others = [i for i in range(len(self.rooms)) if i != self.room_of(goal)]
            return self.rooms[others[random.randint(len(others))]].sample(random)
        while True:
            start = self.start.sample(random)
            if np.linalg.norm(start - goal) > self.min_distance:
                return start

    def is_free(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points (..., 2) are inside the interior and at least ``margin`` from walls."""
        xy = np.asarray(xy, dtype=np.float64)
        free = np.all(np.abs(xy) <= self.half_size - margin, axis=-1)
        for cx, cy, hx, hy in self.walls:
            inside = (np.abs(xy[..., 0] - cx) < hx + margin) & (np.abs(xy[..., 1] - cy) < hy + margin)
            free &= ~inside
        return free


MAX_EXTENT = 4000.0  # m: a 4 km maze's 1 m visitation maps hold 16 M cells (the open field is 450 m)


def boxes_from_grid(rows: Sequence[str], cell: float, wall: str = "#") -> np.ndarray:
    """Merged wall boxes ``(n, 4)`` of a text grid centred on the origin.

    Row 0 is the top (largest y), column 0 the left (smallest x). Greedy merge: each
    unused wall cell starts a box that grows right as far as possible, then down
    while the whole row segment is unused wall; straight wall runs become one box.
    """
    grid = np.array([[ch == wall for ch in row] for row in rows], dtype=bool)
    n_rows, n_cols = grid.shape
    used = np.zeros_like(grid)
    boxes = []
    for r in range(n_rows):
        for c in range(n_cols):
            if not grid[r, c] or used[r, c]:
                continue
            c1 = c
            while c1 + 1 < n_cols and grid[r, c1 + 1] and not used[r, c1 + 1]:
                c1 += 1
            r1 = r
            while r1 + 1 < n_rows and np.all(grid[r1 + 1, c : c1 + 1] & ~used[r1 + 1, c : c1 + 1]):
                r1 += 1
            used[r : r1 + 1, c : c1 + 1] = True
            cx = ((c + c1) / 2 - (n_cols - 1) / 2) * cell
            cy = ((n_rows - 1) / 2 - (r + r1) / 2) * cell
            boxes.append((cx, cy, (c1 - c + 1) * cell / 2, (r1 - r + 1) * cell / 2))
    return np.array(boxes, dtype=np.float64).reshape(-1, 4)


#: Characters of a text grid: wall, free, start cell, goal cell.
GRID_CHARS = "#.SG"
_GRID_KEYS = ("cell", "name")


def _parse_grid_text(text: str) -> tuple[list[str], dict[str, str]]:
    """Rows and ``key: value`` header lines (before the first row) of a grid's text."""
    rows, header = [], {}
    for line in text.splitlines():
        line = line.rstrip()
        if not line:
            continue
        if not rows and ":" in line:
            key, value = (part.strip() for part in line.split(":", 1))
            if key not in _GRID_KEYS:
                raise ValueError(f"layout grid: unknown header {key!r}; allowed: {', '.join(_GRID_KEYS)}")
            header[key] = value
        else:
            rows.append(line)
    return rows, header


def _cell_box(cells: np.ndarray, mark: str, what: str) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1) of the one filled rectangle of ``mark`` cells, or ValueError."""
    r, c = np.nonzero(cells == mark)
    if r.size == 0:
        raise ValueError(f"layout grid: no {what}; mark its cells with {mark!r}")
    box = (int(r.min()), int(r.max()), int(c.min()), int(c.max()))
    if r.size != (box[1] - box[0] + 1) * (box[3] - box[2] + 1):
        raise ValueError(f"layout grid: the {what} cells {mark!r} must form one filled rectangle")
    return box


def _connected(free: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Whether cell ``b`` is reachable from ``a`` through 4-connected ``free`` cells."""
    seen, queue = {a}, collections.deque([a])
    while queue:
        r, c = queue.popleft()
        if (r, c) == b:
            return True
        for v in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if free[v] and v not in seen:  # the border is walls: no index leaves the grid
                seen.add(v)
                queue.append(v)
    return False


def grid_layout(
    grid: str | Sequence[str], cell: float | None = None, *, clearance: float = 0.0, name: str | None = None,
    wall_half_height: float = 0.5,
) -> Layout:
    r"""A :class:`Layout` from a text grid of square cells: ``#`` wall, ``.`` free, ``S`` start, ``G`` goal.

    ``grid`` is a sequence of rows or a text whose first lines may be ``cell: <m>`` and
    ``name: <name>`` headers (the format of the recipes' ``--layout FILE``). Row 0 is the
    top (largest y); the grid is centred on the origin and padded with walls to a square.
    The border must be walls. ``S`` and ``G`` cells each form one filled rectangle; the
    start and goal regions are those rectangles shrunk by ``clearance`` metres on every
    side (so a robot of that reach never starts inside a wall). The goal must be reachable
    from the start through side-by-side free cells. Bad grids raise ``ValueError`` with a
    one-line message.

    >>> maze = grid_layout("cell: 2\n#####\n#S.G#\n#####", clearance=0.5)
    >>> maze.half_size, maze.start.low.tolist(), maze.goal.high.tolist()
    (3.0, [-2.5, -0.5], [2.5, 0.5])
    """
    if isinstance(grid, str):
        rows, header = _parse_grid_text(grid)
        if "cell" in header:
            try:
                header_cell = float(header["cell"])
            except ValueError:
                raise ValueError(f"layout grid: cell must be a number of metres, got {header['cell']!r}") from None
            if cell is not None and float(cell) != header_cell:
                raise ValueError(f"layout grid: cell given twice ({cell} and the header's {header_cell})")
            cell = header_cell
        name = header.get("name", name)
    else:
        rows = [str(row) for row in grid]
    if cell is None:
        raise ValueError("layout grid: no cell size; give cell= or a 'cell: <m>' header line")
    cell = float(cell)
    if not (np.isfinite(cell) and cell > 0):
        raise ValueError(f"layout grid: cell must be > 0 metres, got {cell}")
    if len(rows) < 3 or len({len(row) for row in rows}) != 1:
        raise ValueError(f"layout grid: needs >= 3 rows of one length, got lengths {[len(row) for row in rows]}")
    if cell * max(len(rows), len(rows[0])) > MAX_EXTENT:
        raise ValueError(f"layout grid: the maze spans {cell * max(len(rows), len(rows[0])):g} m; at most "
                         f"{MAX_EXTENT:g} m (cell * cells), since the trainer keeps a visitation map of 1 m cells")
    cells = np.array([list(row) for row in rows])
    bad = ~np.isin(cells, list(GRID_CHARS))
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ValueError(f"layout grid: row {r} column {c} is {str(cells[r, c])!r}; allowed: {' '.join(GRID_CHARS)}")
    border = np.concatenate((cells[0], cells[-1], cells[:, 0], cells[:, -1]))
    if np.any(border != "#"):
        raise ValueError("layout grid: the border (first and last row and column) must be walls '#'")
    start, goal = _cell_box(cells, "S", "start"), _cell_box(cells, "G", "goal")
    free = cells != "#"
    if not _connected(free, (start[0], start[2]), (goal[0], goal[2])):
        raise ValueError("layout grid: the goal 'G' is unreachable from the start 'S' through free cells")
    n_rows, n_cols = cells.shape
    n = max(n_rows, n_cols)
    top, left = (n - n_rows) // 2, (n - n_cols) // 2
    square = np.full((n, n), "#")
    square[top : top + n_rows, left : left + n_cols] = np.where(free, ".", "#")

    def region(box: tuple[int, int, int, int], what: str) -> Region:
        r0, r1, c0, c1 = box
        x0 = (left + c0 - n / 2) * cell + clearance
        x1 = (left + c1 + 1 - n / 2) * cell - clearance
        y0 = (n / 2 - top - r1 - 1) * cell + clearance
        y1 = (n / 2 - top - r0) * cell - clearance
        if x0 > x1 or y0 > y1:
            raise ValueError(f"layout grid: the {what} cells are narrower than twice the robot's clearance "
                             f"{clearance:g} m; mark more cells or use a larger cell")
        return Region([x0, y0], [x1, y1])

    return Layout(
        name=name or "grid",
        walls=boxes_from_grid(["".join(row) for row in square], cell),
        half_size=(n - 2) / 2 * cell,
        start=region(start, "start"),
        goal=region(goal, "goal"),
        wall_half_height=wall_half_height,
    )


@dataclasses.dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """Free-space grid over a layout's interior: ``free[iy, ix]``, row 0 at the lowest y.

    Cell ``(iy, ix)`` covers ``origin + cell * [ix, iy]`` to ``origin + cell * [ix+1, iy+1]``
    (plot with ``imshow(free, origin="lower", extent=...)``).
    """

    free: np.ndarray
    origin: np.ndarray
    cell: float

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax), as matplotlib's ``imshow(extent=...)`` wants it."""
        ny, nx = self.free.shape
        x0, y0 = self.origin
        return (x0, x0 + nx * self.cell, y0, y0 + ny * self.cell)

    def index(self, xy: np.ndarray) -> tuple[int, int]:
        """(iy, ix) of the cell containing ``xy`` (clipped to the grid)."""
        ix, iy = np.floor((np.asarray(xy, dtype=np.float64) - self.origin) / self.cell).astype(int)
        ny, nx = self.free.shape
        return int(np.clip(iy, 0, ny - 1)), int(np.clip(ix, 0, nx - 1))

    def center(self, iy: int, ix: int) -> np.ndarray:
        return self.origin + self.cell * (np.array([ix, iy], dtype=np.float64) + 0.5)


def occupancy_grid(layout: Layout, cell: float = 0.5, margin: float = 0.0) -> OccupancyGrid:
    """Cells whose centre is inside the interior and ``margin`` away from every wall.

    ``margin`` inflates the walls, e.g. by a robot's radius for a planner.
    """
    n = int(np.ceil(2 * layout.half_size / cell - 1e-9))
    origin = np.full(2, -n * cell / 2)  # centred, so grids of the cell size align with walls
    centres = origin[0] + cell * (np.arange(n) + 0.5)
    xy = np.stack(np.meshgrid(centres, centres, indexing="xy"), axis=-1)  # [iy, ix, 2]
    return OccupancyGrid(free=layout.is_free(xy, margin), origin=origin, cell=float(cell))


def shortest_path(
    grid: OccupancyGrid, start: np.ndarray, goal: np.ndarray, diagonal: bool = False
) -> np.ndarray:
    """BFS over free cells from ``start``'s cell to ``goal``'s cell; cell centres (k, 2).

    ``diagonal`` allows 8-connected moves, but never cutting a blocked corner.
    Raises ``ValueError`` if the goal cell cannot be reached.
    """
    moves = [(1, 0), (-1, 0), (0, 1), (0, -1)]
    if diagonal:
        moves += [(1, 1), (1, -1), (-1, 1), (-1, -1)]
    free = grid.free
    ny, nx = free.shape
    s, g = grid.index(start), grid.index(goal)
    if not (free[s] and free[g]):
        raise ValueError(f"shortest_path: start cell {s} or goal cell {g} is not free")
    parent = {s: s}
    queue = collections.deque([s])
    while queue and g not in parent:
        iy, ix = queue.popleft()
        for dy, dx in moves:
            v = (iy + dy, ix + dx)
            if not (0 <= v[0] < ny and 0 <= v[1] < nx) or v in parent or not free[v]:
                continue
            if dy and dx and not (free[iy + dy, ix] and free[iy, ix + dx]):
                continue
            parent[v] = (iy, ix)
            queue.append(v)
    if g not in parent:
        raise ValueError(f"shortest_path: goal cell {g} is unreachable from {s}")
    path = [g]
    while path[-1] != s:
        path.append(parent[path[-1]])
    return np.array([grid.center(*c) for c in reversed(path)])


def path_distances(grid: OccupancyGrid, start: np.ndarray) -> np.ndarray:
    """Shortest 4-connected path length (m) over free cells from ``start``'s cell to every
    cell's centre, ``[ny, nx]``; ``inf`` where blocked or unreachable. In a maze this is how
    far a point is along the corridor, which the straight-line distance is not."""
    free = grid.free
    ny, nx = free.shape
    s = grid.index(start)
    dist = np.full(free.shape, np.inf)
    if not free[s]:
        raise ValueError(f"path_distances: start cell {s} is not free")
    dist[s] = 0.0
    queue = collections.deque([s])
    while queue:
        iy, ix = queue.popleft()
        for v in ((iy + 1, ix), (iy - 1, ix), (iy, ix + 1), (iy, ix - 1)):
            if 0 <= v[0] < ny and 0 <= v[1] < nx and free[v] and dist[v] == np.inf:
                dist[v] = dist[iy, ix] + grid.cell
                queue.append(v)
    return dist


def corridor_cells(layout: Layout, cell: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The free cells reachable from the centre of ``layout``'s start region: their centres
    ``[n, 2]`` (row-major order) and their :func:`path_distances` (m) ``[n]``, the distance
    along the corridor that maze diagnostics draw goals and visits by."""
    grid = occupancy_grid(layout, cell=cell)
    dist = path_distances(grid, (layout.start.low + layout.start.high) / 2)
    iy, ix = np.nonzero(np.isfinite(dist))
    return np.array([grid.center(a, b) for a, b in zip(iy, ix)]).reshape(-1, 2), dist[iy, ix]


def path_length(path: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=-1)))


def _cage(inner: float, thickness: float = 0.25) -> list[tuple[float, float, float, float]]:
    """Four outer walls with inner faces at +-inner; the long walls close the corners."""
    c, long = inner + thickness, inner + 2 * thickness
    return [(0.0, c, long, thickness), (0.0, -c, long, thickness), (c, 0.0, thickness, inner), (-c, 0.0, thickness, inner)]


#: ``four_rooms(rooms=...)`` values: the paper's fixed task or HAC's random room pairs.
FOUR_ROOMS_TASKS = ("diagonal", "random")


def four_rooms(rooms: str = "diagonal") -> Layout:
    """HAC's ant four rooms (16 x 16 m, 3 m doorways).

    ``rooms="diagonal"`` (the paper's task): start in a 1 m square in the bottom-left room,
    goal in one in the top-right room. ``rooms="random"`` (HAC's four-rooms task): goal in
    a uniformly chosen room, start in one of the other three, each (x, y) uniform in
    ``[3, 6.5]^2`` with the room's signs (LEVY ``AFR3/environment.py``).
    """
    if rooms not in FOUR_ROOMS_TASKS:
        raise ValueError(f"four_rooms: rooms must be one of {FOUR_ROOMS_TASKS}, got {rooms!r}")
    walls = _cage(8.0) + [
        (0.0, 0.0, 0.5, 3.5),  # centre cross, vertical arm
        (0.0, 0.0, 3.5, 0.5),  # centre cross, horizontal arm
        (7.25, 0.0, 0.75, 0.5),  # stick-outs: doorways span |coord| in [3.5, 6.5]
        (-7.25, 0.0, 0.75, 0.5),
        (0.0, 7.25, 0.5, 0.75),
        (0.0, -7.25, 0.5, 0.75),
    ]
    if rooms == "random":
        signs = np.array([(1, 1), (-1, 1), (-1, -1), (1, -1)], dtype=np.float64)  # quadrants I-IV
        regions = tuple(Region(np.minimum(3.0 * s, 6.5 * s), np.maximum(3.0 * s, 6.5 * s)) for s in signs)
        box = Region([-6.5, -6.5], [6.5, 6.5])
        return Layout(name="four_rooms", walls=walls, half_size=8.0, start=box, goal=box,
                      wall_half_height=1.0, rooms=regions)
    return Layout(
        name="four_rooms",
        walls=walls,
        half_size=8.0,
        start=Region([-5.5, -5.5], [-4.5, -4.5]),
        goal=Region([4.5, 4.5], [5.5, 5.5]),
        wall_half_height=1.0,
    )


def open_field(half_size: float = 225.0) -> Layout:
    """A 450 x 450 m field (367x HAC reacher's area); start at the centre, goal near a corner.

    The goal region is 10 m inside the top-right corner, so start-to-goal >= 301 m.
    """
    g = half_size - 10.0
    return Layout(
        name="open_field",
        walls=_cage(half_size),
        half_size=half_size,
        start=Region([-1.0, -1.0], [1.0, 1.0]),
        goal=Region([g - 1.0, g - 1.0], [g + 1.0, g + 1.0]),
        wall_half_height=0.5,
    )


# Square spiral on a 17 x 17 grid of 3 m cells (51 m square, 3 m corridors and walls),
# carved inwards from the bottom-right corner; the corridor centre line from the centre
# cell to the bottom-right cell is 122 moves of 3 m = 366 m (tests check it with BFS).
SPIRAL_CELL = 3.0
SPIRAL_ROWS = (
    "#################",
    "#...............#",
    "#.#############.#",
    "#.#...........#.#",
    "#.#.#########.#.#",
    "#.#.#.......#.#.#",
    "#.#.#.#####.#.#.#",
    "#.#.#.#...#.#.#.#",
    "#.#.#.#...#.#.#.#",
    "#.#.#.#.#.#.#.#.#",
    "#.#.#.###.#.#.#.#",
    "#.#.#.....#.#.#.#",
    "#.#.#######.#.#.#",
    "#.#.........#.#.#",
    "#.###########.#.#",
    "#.............#.#",
    "#################",
)


def spiral_maze() -> Layout:
    """The spiral: start in the centre cell, goal in the bottom-right cell (the outer end)."""
    n = len(SPIRAL_ROWS)
    end = (n - 3) / 2 * SPIRAL_CELL  # centre of the last interior cell: 21 m
    return Layout(
        name="spiral_maze",
        walls=boxes_from_grid(SPIRAL_ROWS, SPIRAL_CELL),
        half_size=(n - 2) / 2 * SPIRAL_CELL,
        start=Region([-0.5, -0.5], [0.5, 0.5]),
        goal=Region([end - 0.5, -end - 0.5], [end + 0.5, -end + 0.5]),
        wall_half_height=0.5,
    )


def reacher(half_width: float = 11.75, sample_range: float = 9.5, min_distance: float = 8.0) -> Layout:
    """HAC's ant reacher: a 23.5 m cage; start and goal uniform in +-9.5, > 8 m apart."""
    if not 0 < sample_range < half_width:
        raise ValueError(f"reacher: need 0 < sample_range < half_width, got {sample_range}, {half_width}")
    if min_distance >= 2 * np.sqrt(2) * sample_range:
        raise ValueError(f"reacher: min_distance {min_distance} is unreachable with sample_range {sample_range}")
    box = Region([-sample_range] * 2, [sample_range] * 2)
    return Layout(
        name="reacher",
        walls=_cage(half_width),
        half_size=half_width,
        start=box,
        goal=box,
        min_distance=min_distance,
        wall_half_height=0.4,
    )


LAYOUTS: dict[str, Callable[..., Layout]] = {
    "four_rooms": four_rooms,
    "open_field": open_field,
    "spiral_maze": spiral_maze,
    "reacher": reacher,
}
