"""Train HACx or a baseline on the open field domain.

Examples:
    python recipes/open_field.py --walker point --method hacx --episodes 200
    python recipes/open_field.py --method hac --seed 0 1 2 --out runs/open_field/ant_hac --plot
    python recipes/open_field.py --out runs/open_field/ant_hacx --resume
"""

from hacx_torchrl.cli import main  # parses first; torch only once the arguments are good

if __name__ == "__main__":
    main("open_field")
