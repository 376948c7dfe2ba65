"""Maze layouts of the paper's navigation tasks (Appendix C, Figure 2), as data.

Each layout is a 13 x 13 character grid: ``+``, ``-`` and ``|`` are walls, a space is free and ``S`` is
the fixed start (also free). Maze A was generated with a public maze generator (N=4, W=H=3); B and C were
hand-picked. In Maze C the enclosed central area is free but unreachable from ``S`` (unreachable goals).
"""

MAZE_A: tuple[str, ...] = (
    "+--+--+--+--+",
    "|S |        |",
    "|  |        |",
    "+  +  +--+  +",
    "|     |     |",
    "|     |     |",
    "+  +  +  +  +",
    "|  |     |  |",
    "|  |     |  |",
    "+  +  +  +  +",
    "|     |     |",
    "|     |     |",
    "+--+--+--+--+",
)

MAZE_B: tuple[str, ...] = (
    "+--+--+--+--+",
    "|          S|",
    "|           |",
    "+  +--+--+  +",
    "|        |  |",
    "|        |  |",
    "+  +     +  +",
    "|  |     |  |",
    "|  |     |  |",
    "+  +--+--+  +",
    "|           |",
    "|           |",
    "+--+--+--+--+",
)

MAZE_C: tuple[str, ...] = (
    "+--+--+--+--+",
    "|           |",
    "|           |",
    "+  +--+--+  +",
    "|  |     |  |",
    "|  |     |  |",
    "+  +     +  +",
    "|  |     |  |",
    "|  |     |  |",
    "+  +--+--+  +",
    "|           |",
    "|S          |",
    "+--+--+--+--+",
)

#: Layout of every registered maze, by name (``MazeA`` is registered as ``MazeA-v0``).
MAZE_LAYOUTS: dict[str, tuple[str, ...]] = {"MazeA": MAZE_A, "MazeB": MAZE_B, "MazeC": MAZE_C}

#: Characters that are walls.
WALL_CHARS = frozenset("+-|")
#: Character of the start cell.
START_CHAR = "S"
