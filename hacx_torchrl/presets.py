"""The paper's methods as plain settings (no torch): what :func:`~hacx_torchrl.hierarchy.preset` builds from.

Kept apart from :mod:`hacx_torchrl.hierarchy` (which imports torch) so that the recipes'
command line (:mod:`hacx_torchrl.run_config`, :mod:`hacx_torchrl.cli`) can name and check the
methods without importing torch; ``hacx_torchrl.hierarchy.PRESETS`` is this dict.
"""

from __future__ import annotations

from hacx_torchrl import defaults as D

__all__ = ["PRESETS"]

# "top": pi_e on the top level only; "growing": HACx's noise, more at higher levels (hierarchy.preset)
PRESETS: dict[str, dict] = {
    "hac": dict(levels=D.PAPER_LEVELS, exploration="none"),
    "hacx": dict(levels=D.PAPER_LEVELS, exploration="top", noise="growing"),
    "rnd": dict(levels=1, exploration="top"),
    "chac": dict(levels=D.PAPER_LEVELS, exploration="curiosity"),
}
