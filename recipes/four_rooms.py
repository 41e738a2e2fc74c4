"""Train HACx or a baseline on the four rooms domain.

Examples:
    python recipes/four_rooms.py --walker point --method hacx --episodes 200
    python recipes/four_rooms.py --method hac --seed 0 1 2 --out runs/four_rooms/ant_hac --plot
    python recipes/four_rooms.py --out runs/four_rooms/ant_hacx --resume
"""

from hacx_torchrl.cli import main  # parses first; torch only once the arguments are good

if __name__ == "__main__":
    main("four_rooms")
