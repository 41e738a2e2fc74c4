"""Train HACx or a baseline on the reacher domain.

Examples:
    python recipes/reacher.py --walker point --method hacx --episodes 200
    python recipes/reacher.py --method hac --seed 0 1 2 --out runs/reacher/ant_hac --plot
    python recipes/reacher.py --out runs/reacher/ant_hacx --resume
"""

from hacx_torchrl.experiment import main

if __name__ == "__main__":
    main("reacher")
