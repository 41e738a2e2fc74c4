"""Train HACx or a baseline on the reacher domain.

Examples:
    python recipes/reacher.py --walker point --method hacx --episodes 200
    python recipes/reacher.py --method hac --seed 0 1 2 --out runs/reacher/ant_hac --plot
    python recipes/reacher.py --out runs/reacher/ant_hacx --resume
"""

from hacx_torchrl.cli import main  # parses first; torch only once the arguments are good

if __name__ == "__main__":
    main("reacher")
