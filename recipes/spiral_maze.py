"""Train HACx or a baseline on the spiral maze domain.

Examples:
    python recipes/spiral_maze.py --walker point --method hacx --episodes 200
    python recipes/spiral_maze.py --method hac --seed 0 1 2 --out runs/spiral_maze/ant_hac --plot
    python recipes/spiral_maze.py --out runs/spiral_maze/ant_hacx --resume
"""

from hacx_torchrl.cli import main  # parses first; torch only once the arguments are good

if __name__ == "__main__":
    main("spiral_maze")
