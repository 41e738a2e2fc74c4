"""Train HACx or a baseline in your own maze: a text grid file (docs/envs.md, "Your own maze").

Examples:
    python recipes/maze.py --layout recipes/mazes/small_maze.txt --walker point --point-speed 0.2 --method hacx
    python recipes/maze.py --layout my_maze.txt --method hac --seed 0 1 2 --out runs/maze/ant_hac --plot
"""

from hacx_torchrl.cli import main  # parses first; torch only once the arguments are good

if __name__ == "__main__":
    main("maze")
