"""Every default of a run in one place, each with where it comes from.

HAC: Levy et al.'s public reference code (ant environments; ``shared/reference/``), the
paper: HAC Explore (HACx), this project: a choice made here (with the reason). The
component configs (:class:`~hacx_torchrl.HierarchyConfig`, :class:`~hacx_torchrl.TrainerConfig`),
the presets and the recipes' :class:`~hacx_torchrl.run_config.RunConfig` read these names
instead of repeating a number (docstrings may quote them).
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
# pi_e's return step (HierarchyConfig.explore_return; Go-Explore's "return, then explore"): the
# lookahead (m of planned path) of the top level's subgoals on the way to a rarely visited cell,
# 0 = off (the paper's pi_e). Why an option: on the slow-point spiral pi_e's rows almost never
# reach a "new" state, the frontier lying ~10 top attempts of -1 away, while the trained levels
# follow routes over the visited cells 20 m ahead to their end (docs/results.md, "A top level
# that plans over the run's own replay"). RETURN_CELL: the graph's cell (m), the visited-cells metric's.
EXPLORE_RETURN = 0.0
RETURN_CELL = 1.0
# Actions without a cell of planned path gained before the return gives up. Why not "one attempt":
# at 300 episodes on the spiral the median attempt of levels 0-2 under 4-8 m waypoints gains
# nothing, yet they reach the corridor's end (diagnose.py --waypoints, docs/results.md "pi_e's
# return step"); one level-2 attempt is at most 1,000 actions there.
RETURN_PATIENCE = 500
# Halve the return's lookahead after an attempt that gains no cell (HierarchyConfig.return_shrink).
# Why an option: the levels below head straight for a subgoal, and the state 10 m of path ahead of
# the spiral's start lies behind a wall; in some phases of training (HACx+return seed 4, episodes
# 350-399 and 470-502) every return failed on that first hop. From that seed's 500-episode
# checkpoint, 6 returns each, patience 2,500: goal returns arrived 1 of 6 with the fixed lookahead,
# 4 of 6 (the other 2 within 3 m) with the halving; pi_e's 2 and 6 of 6. With patience 500 both
# gave 0 of 6: one failed level-2 attempt (1,000 actions) outlasts it. False: the rule of the
# committed --explore-return runs.
RETURN_SHRINK = False
# pi_g's return to the goal (HierarchyConfig.goal_return; needs explore_return's graph): once a
# training episode has visited the end goal's cell, pi_g's training episodes route there the
# same way, so that the top level's rows under the task's own goal include routes that reach it.
# Why an option: with the return HACx's training episodes came within 1 m of the spiral's goal
# 32-59 times by 600-1,000 episodes, yet its greedy test never did: under that fixed goal the top
# critic is -H for every subgoal (docs/results.md, "What the top critic ranks"). False: the paper's pi_g.
GOAL_RETURN = False
# With GOAL_RETURN: the weight of pi_g's top actor imitating a goal return's subgoals
# (TrainerConfig.route_imitation; squared distance in subgoal units). Why an option: with the goal
# return, greedy pi_g still never reached the spiral's goal, its top critic rating untried subgoals
# above the route's; with weight 1 (m^-2) seeds 3 and 4 reach it greedily from episode 200-300 on
# (success 0.60 / 0.82 at 1,000, HAC 0 / 0; docs/results.md, "pi_g's top actor imitating the goal
# returns"). 0: off, the paper's DDPG actor.
ROUTE_IMITATION = 0.0
# Which of those proposals it imitates (TrainerConfig.route_rows). all: every one. reached: only those
# whose attempt the levels below reached. Why an option: route-imitation seed 0 collapsed (greedy
# success 0.96 at 500 episodes, 0.04 at 1,000) with its top level re-proposing the route's first
# subgoal ~8 m south that the levels below missed for 1,000 actions at a time; the returns recover by
# halving their lookahead after a miss, and only "reached" teaches the actor those shorter hops.
ROUTE_ROWS = "all"
ROUTE_ROWS_CHOICES = ("all", "reached")
HIDDEN = (64, 64, 64)  # HAC: 3 x 64 ReLU
GAMMA = 0.98  # HAC
CHAC_ETA = 0.5  # CHAC: weight of the extrinsic reward
# The networks' inputs. raw: HAC's (states and goals as they are). bounds: every coordinate
# that a goal space bounds (positions, subgoal velocities) divided by max(|low|, |high|, 1),
# so a 450 m field's +-225 m enter as +-1. Measured on the slow-point open field
# (docs/results.md, "Level 0 on the 450 m open field"): it keeps HAC's top-level critic off
# its floor, but level 0's critic saturates sooner (its 0.5 m threshold becomes 0.0022).
# state: only the state's coordinates divided so (goals and actions stay in metres), meant
# for goal_input="relative", whose goal offsets are small and need their metre resolution.
# Measured with relative goals on the open field: level 0 then heads for its subgoal
# everywhere (cos +0.95 at 0-200 m), but the upper levels' raw offsets of hundreds of metres
# pin their critics at the -H floor (z median +500 to +2,700 at 250-350 episodes).
# upper: "bounds" for every input except level 0's goal, which stays in metres. Measured
# (relative goals, open field): level 0 heads everywhere, but level 1's critic saturates
# (z +33 to +107, greedy subgoals 24-83 m away where it reaches 2 m): its few-metre offsets
# enter as ~0.01. levels: the state as "bounds", level i's goal and subgoal action divided by
# min(bound, H_0 * ... * H_{i-1}) (1, 10, 100, 225 on the open field with H = 10).
INPUT_SCALES = ("raw", "bounds", "state", "upper", "levels")
INPUT_SCALE = "raw"
# How goals (and, above level 0, subgoal actions in the critics) enter the networks.
# absolute: HAC's. relative: as offsets g - project(s) from where the state is, so that a
# level's "which way to the goal" does not have to be recomputed from two large absolute
# coordinates at every place on the map. Measured on the slow-point open field (docs/results.md,
# "Level 0 away from the centre"): with absolute inputs greedy level 0 heads for a 1.5 m
# subgoal near the centre (cos 0.85-0.93) but not 50-200 m out (median cos -0.11 to 0.14).
GOAL_INPUTS = ("absolute", "relative")
GOAL_INPUT = "absolute"
# Which goals a subgoal-test penalty row (-H, no bootstrap) carries. goal: HAC's, the level's
# own goal. also-subgoal: a second row whose goal is the missed subgoal itself. The penalty
# does not depend on the goal, and without such rows "propose the goal itself" is only ever
# seen where it was reached (hindsight rows), so a critic rates it one attempt for any goal:
# measured on the slow-point spiral, the top level's greedy subgoal is the goal at every
# distance 2-250 m along the corridor, rated Q -0.1 to -1.0 (docs/results.md, "Why the spiral
# is not solved").
PENALTY_GOALS = ("goal", "also-subgoal")
PENALTY_GOAL = "goal"

# How training episodes are collected. serial: HAC's loop, each episode acting with the actors
# its predecessor's updates left. ahead: the next episode runs in a second process
# (CollectorProcess) while this one's updates run, acting with the actors from before them: a
# one-episode policy lag, which changes what is learned, for a second core's throughput
# (docs/benchmarks.md, "Collecting ahead").
COLLECTS = ("serial", "ahead")
COLLECT = "serial"

# ----- the schedule (TrainerConfig) -----
EPISODES = 1000  # this project's budget per run (HAC's four rooms ran 1,000+)
PRETRAIN_EPISODES = 30  # HAC's four rooms: 30 pre-training episodes
UPDATES = 40  # HAC: updates per level per episode
BATCH_SIZE = 1024  # HAC
LR = 1e-3  # HAC: Adam, actors and critics
# A penalty on every level's actor tanh argument z (weight of mean(z ** 2) in its loss) and a
# margin m keeping every level's clipped TD target in [-(1 - m) H, 0]. HAC has neither (0, 0).
# Why options: a saturated tanh or a sigmoid critic whose targets are all -H gets no gradient
# back (docs/results.md "Why the ant stalls on some seeds"); z's penalty has a gradient 2 z that
# grows with the saturation, and the margin bounds the critic's logit by ln((1 - m) / m).
PREACT_L2 = 0.0  # HAC's; the ant's default is ANT_PREACT_L2 (WALKER_DEFAULTS)
TARGET_MARGIN = 0.0  # HAC's; the ant's default is ANT_TARGET_MARGIN
# The ant's (session 18): on the paper's diagonal four rooms (3 levels, 2,000 episodes) they took
# HACx seeds 2, 3 and 4 to >= 50 % greedy success, seeds that never left the start room without
# them, and HAC's learning seeds 0 and 1 to 50 % 200-500 episodes earlier (docs/results.md,
# "Saturation penalties in full runs").
ANT_PREACT_L2 = 0.001
ANT_TARGET_MARGIN = 0.01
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
# pi_e's critic output. sigmoid: HAC's -H * sigmoid(.) for every critic. Once new states are
# rare, every pi_e target is -H, the sigmoid saturates at the floor and pi_e's actor and critic
# get no gradient (measured: docs/results.md "pi_e's critic at the floor"). linear: -q_init +
# MLP(.), targets still clipped to [-H, 0].
EXPLORE_CRITIC = "sigmoid"
EXPLORE_REWARDS = ("current", "stored")
# Where pi_e's "new" comes from: rnd (the paper's RND curriculum) or count (variants.CountNovelty: visit
# counts of the same 1 m cells frozen per phase; issue 42's ablation row e).
NOVELTY = "rnd"
NOVELTIES = ("rnd", "count")
# When pi_e's RND reward is judged. current: at every sample, by the current predictor (rows of
# past phases read -1 once their states are learned). stored: once, when the row is stored, by
# the predictor of its phase, and kept with the row (HAC's code stores rewards with the
# transition). Measured on the slow-point open field: with "current" a phase's rows are ~2 % of
# pi_e's buffer, so its sampled "new" share is ~0.0005 (docs/results.md "When pi_e's reward is judged").
EXPLORE_REWARD = "current"
RND_EPSILON = 0.5  # this project: novelty threshold, in units of the target codes' spread (RNDCurriculum)
RND_UPDATE_STEPS = 500  # this project: Adam steps of the end-of-phase "large update" (the paper gives no size)

# ----- per domain and per walker (the recipes) -----
# Training episodes, HAC pre-training episodes and RND phase length per domain. HAC's four
# rooms ran 1,000+ episodes with 30 pre-training episodes; its reacher 25; the long
# domains' budgets are this project's choice, sized to the 2-core machine.
DOMAIN_DEFAULTS: dict[str, dict] = {
    "four_rooms": dict(episodes=EPISODES, pretrain=PRETRAIN_EPISODES, rnd_phase=RND_PHASE),
    "open_field": dict(episodes=EPISODES, pretrain=PRETRAIN_EPISODES, rnd_phase=RND_PHASE),
    "spiral_maze": dict(episodes=EPISODES, pretrain=PRETRAIN_EPISODES, rnd_phase=RND_PHASE),
    "reacher": dict(episodes=EPISODES, pretrain=25, rnd_phase=RND_PHASE),
    "maze": dict(episodes=EPISODES, pretrain=PRETRAIN_EPISODES, rnd_phase=RND_PHASE),  # recipes/maze.py: your own grid
}

# Per walker: the exploration settings that learned on it here. The ant uses HAC's 2019
# settings (noise 0.1 on every level and for every method, random actions 0.2, no
# pre-training): with them the 3-level ant reacher learns (HAC 46 %, HACx 58 % at 500
# episodes), with HAC's final ones (noise 0.2, random 0.3, pre-training 25/30) it did not
# (2 % at 400); HACx's growing noise would give level 1's subgoals the velocity noise that
# keeps level 0 from walking (docs/algorithm.md "Exploration settings"). The ant also gets the
# saturation options (ANT_PREACT_L2, ANT_TARGET_MARGIN, above). The point keeps the presets' and
# HAC's final settings and no saturation options, which learned on it. Explicit flags override these.
WALKER_DEFAULTS: dict[str, dict] = {
    "ant": dict(noise=[0.1], random_action_prob=0.2, pretrain=0, preact_l2=ANT_PREACT_L2,
                target_margin=ANT_TARGET_MARGIN),
    "point": dict(),
}
