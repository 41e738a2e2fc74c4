"""Every default of a run in one place, each with where it comes from.

HAC: Levy et al.'s public reference code (ant environments; ``shared/reference/``), the
paper: HAC Explore (HACx), this project: a choice made here (with the reason). The
component configs (:class:`~hacx_torchrl.HierarchyConfig`, :class:`~hacx_torchrl.TrainerConfig`),
the presets and the recipes' :class:`~hacx_torchrl.run_config.RunConfig` read these names
instead of repeating a number (docstrings may quote them). One line per default; the
measurements behind this project's choices are in ``docs/journal/defaults_findings.md``
("findings" below), one section per default.
"""

from __future__ import annotations

# ----- the hierarchy (HierarchyConfig, presets) -----
HAC_LEVELS = 3  # HAC's ant code: 3 levels (HierarchyConfig's default)
PAPER_LEVELS = 4  # the paper's HACx/HAC/CHAC comparisons: 4 levels (the presets' and recipes' default)
HORIZON = 10  # HAC: H = time_scale 10 per level
NOISE = 0.2  # HAC (final code): Gaussian std, fraction of each level's half-range
HACX_NOISE_BOTTOM, HACX_NOISE_STEP = 0.1, 0.1  # the paper says "more noise higher up"; the numbers are this project's
RANDOM_ACTION_PROB = 0.3  # HAC (final code)
SUBGOAL_TEST_PROB = 0.3  # HAC
NUM_REPLAY_GOALS = 2  # HAC's ant code
TAU = 0.6  # the paper: probability that pi_e drives an episode's top level
EXPLORE_RETURN = 0.0  # this project: pi_e's return step's lookahead (m of path); 0 = off, the paper's pi_e (findings)
RETURN_CELL = 1.0  # this project: the return graph's cell (m), the visited-cells metric's (findings, EXPLORE_RETURN)
RETURN_PATIENCE = 500  # this project: actions without a cell of planned path gained before a return gives up (findings)
RETURN_SHRINK = False  # this project: halve the return's lookahead after a miss; off: the committed runs' (findings)
GOAL_RETURN = False  # this project: pi_g's episodes route to a visited end goal; off: the paper's pi_g (findings)
ROUTE_IMITATION = 0.0  # this project: pi_g's top actor imitating the goal returns; 0: the paper's DDPG (findings)
ROUTE_ROWS = "all"  # this project: which goal-return proposals it imitates (findings)
ROUTE_ROWS_CHOICES = ("all", "reached")
HIDDEN = (64, 64, 64)  # HAC: 3 x 64 ReLU
GAMMA = 0.98  # HAC
CHAC_ETA = 0.5  # CHAC: weight of the extrinsic reward
INPUT_SCALES = ("raw", "bounds", "state", "upper", "levels")
INPUT_SCALE = "raw"  # HAC: the networks read states and goals as they are (the other scalings: findings)
GOAL_INPUTS = ("absolute", "relative")
GOAL_INPUT = "absolute"  # HAC: goals (and subgoal actions in the critics) as absolute coordinates (findings)
PENALTY_GOALS = ("goal", "also-subgoal")
PENALTY_GOAL = "goal"  # HAC: a subgoal-test penalty row carries the level's own goal (findings)

COLLECTS = ("serial", "ahead")
COLLECT = "serial"  # HAC's loop: each episode acts with its predecessor's updates (findings; docs/benchmarks.md)

# ----- the schedule (TrainerConfig) -----
EPISODES = 1000  # this project's budget per run (HAC's four rooms ran 1,000+)
PRETRAIN_EPISODES = 30  # HAC's four rooms: 30 pre-training episodes
UPDATES = 40  # HAC: updates per level per episode
BATCH_SIZE = 1024  # HAC
LR = 1e-3  # HAC: Adam, actors and critics
PREACT_L2 = 0.0  # HAC's (none): weight of the actors' tanh-argument penalty; the ant's is ANT_PREACT_L2 (findings)
TARGET_MARGIN = 0.0  # HAC's (none): TD targets kept in [-(1 - m) H, 0]; the ant's is ANT_TARGET_MARGIN (findings)
ANT_PREACT_L2 = 0.001  # this project, the ant's (session 18; findings: "Saturation penalties in full runs")
ANT_TARGET_MARGIN = 0.01  # this project, the ant's (as ANT_PREACT_L2)
MIN_BUFFER = 250  # HAC: a level learns once its buffer holds more
EVAL_EVERY = 100  # HAC: training episodes between tests
TEST_EPISODES = 50  # the paper (HAC: 100)
CHECKPOINT_EVERY = 50  # this project: at most 50 episodes lost to a crash
EPISODES_TO_STORE = 500  # HAC: replay capacity in episodes
HAC_BUFFER_CEILING = 10_000_000  # HAC's formula's cap
MAX_BUFFER_SIZE = 2_000_000  # this project: rows per level, for a 2-core machine's memory
MAP_RESOLUTION = 1.0  # this project: visitation-map cell size (goal-space units)

# ----- the RND curriculum -----
RND_PHASE = 20  # this project: episodes per phase in the recipes (the paper gives no number)
EXPLORE_CRITICS = ("sigmoid", "linear")
EXPLORE_CRITIC = "sigmoid"  # HAC's -H * sigmoid(.) critic for pi_e too; "linear": a gradient at the floor (findings)
EXPLORE_REWARDS = ("current", "stored")
NOVELTY = "rnd"  # the paper: pi_e's "new" from the RND curriculum; "count": variants.CountNovelty (findings)
NOVELTIES = ("rnd", "count")
EXPLORE_REWARD = "current"  # this project: pi_e's RND reward judged at every sample by the current predictor (findings)
RND_EPSILON = 0.5  # this project: novelty threshold, in units of the target codes' spread (RNDCurriculum)
RND_UPDATE_STEPS = 500  # this project: Adam steps of the end-of-phase "large update" (the paper gives no size)

# ----- per domain and per walker (the recipes) -----
# Training episodes, HAC pre-training episodes and RND phase length per domain (HAC's, or this project's; findings).
DOMAIN_DEFAULTS: dict[str, dict] = {
    "four_rooms": dict(episodes=EPISODES, pretrain=PRETRAIN_EPISODES, rnd_phase=RND_PHASE),
    "open_field": dict(episodes=EPISODES, pretrain=PRETRAIN_EPISODES, rnd_phase=RND_PHASE),
    "spiral_maze": dict(episodes=EPISODES, pretrain=PRETRAIN_EPISODES, rnd_phase=RND_PHASE),
    "reacher": dict(episodes=EPISODES, pretrain=25, rnd_phase=RND_PHASE),
    "maze": dict(episodes=EPISODES, pretrain=PRETRAIN_EPISODES, rnd_phase=RND_PHASE),  # recipes/maze.py: your own grid
}

# Per walker: the exploration settings that learned on it here; explicit flags override them. The ant: HAC's
# 2019 settings and the saturation options; the point: the presets' (findings; docs/algorithm.md).
WALKER_DEFAULTS: dict[str, dict] = {
    "ant": dict(noise=[0.1], random_action_prob=0.2, pretrain=0, preact_l2=ANT_PREACT_L2,
                target_margin=ANT_TARGET_MARGIN),
    "point": dict(),
}
