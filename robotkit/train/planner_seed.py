"""``train --seed-replay planner[:EPISODES]``: start the replay with the sampling planner's
own episodes on the run's twin, as the paper starts its replay with an earlier set's.

The planner (``robotkit rollout pendulum --policy mpc``, ``robotkit.control.mpc``) plans on
the twin's model from the state the MCU reports and swings the pendulum up in 27-55 steps,
where R-TD3 from scratch takes 45-81. Its episodes in replay show the critic from the start
what a fast swing-up and catch are worth: at one seed and 200k steps on the default twin,
R-TD3 seeded with 40 planner episodes (20k transitions) reached evaluations of −172 by 85k
steps where the same seed from scratch was at −296 at 100k (``bench/README_train.md``).

The episodes are played once, when a run starts afresh, into ``RUN/planner-transitions``
(written whole and then renamed into place, so a run stopped while the planner plays leaves
nothing half-made; a run restarted before its first checkpoint reuses a finished folder).
Planning is slower than real time (about 160 ms per planned step here), so it needs a twin
device. A catch hands the pendulum to the LQR, which costs nothing, so an episode costs what
its swing-up does: 5-15 s on the default twin, but minutes on ``twin://randomized``, where
the planner's nominal model misses the catch in about half the episodes and plans all 500
steps (measured 23 December 2026: 3 episodes in 8 minutes on a shared core). There, seed
from a folder the planner made on the plain twin (``--seed-replay DIR``). On a real robot,
roll the planner out on its fitted twin
(``robotkit rollout pendulum --policy mpc --device twin://FITTED.toml --save-transitions
DIR``) and seed from ``DIR``.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np

from robotkit.rollout import RolloutPolicy, run_rollout
from robotkit.targets import is_twin
from robotkit.transitions import TransitionRecorder, is_transitions_folder, read_transitions

log = logging.getLogger(__name__)

PLANNER = "planner"
PLANNER_EPISODES = 40
"""Episodes the planner plays by default: 20,000 transitions, a tenth of a 200k-step run
(what the measured runs used)."""
PLANNER_SEED_OFFSET = 1_000
"""The planner's episodes are seeded ``run seed + 1000``: far from the evaluations' (seed +
100), so no evaluation episode starts where a planner episode did."""
FOLDER = "planner-transitions"
REPORT_EVERY = 10


def planner_episodes(seed_replay: str | None) -> int | None:
    """The episodes ``--seed-replay planner[:EPISODES]`` asks for; None for anything else
    (a folder); ValueError for a ``planner:`` count that is not a positive whole number."""
    if seed_replay is None or not (seed_replay == PLANNER or seed_replay.startswith(f"{PLANNER}:")):
        return None
    _, _, count = seed_replay.partition(":")
    if not count:
        return PLANNER_EPISODES
    if not count.isdigit() or int(count) < 1:
        raise ValueError(
            f"--seed-replay planner:EPISODES takes a positive number of episodes, not {count!r}"
        )
    return int(count)


def check_planner_seed(robot: str, device: str, episodes: int) -> None:
    """ValueError unless the planner can play on ``robot``'s ``device``."""
    if robot != "pendulum":
        raise ValueError(f"--seed-replay planner: the planner plans for the pendulum, not {robot}")
    if not is_twin(device):
        raise ValueError(
            f"--seed-replay planner plays on a twin, not {device} (planning is slower than "
            "real time): roll it out on the robot's fitted twin with 'robotkit rollout "
            "pendulum --policy mpc --device twin://FITTED.toml --save-transitions DIR' and "
            "seed from DIR"
        )


def planner_transitions(
    run_path: Path, robot: str, device: str, discrete: bool, seed: int, episodes: int
) -> Path:
    """``RUN/planner-transitions``: the planner's ``episodes`` on ``device``, played now
    unless a finished folder is there."""
    folder = run_path / FOLDER
    if is_transitions_folder(folder) and len(read_transitions(folder).files) == episodes:
        log.info("seeding the replay with the planner's %d episodes in %s", episodes, folder)
        return folder
    shutil.rmtree(folder, ignore_errors=True)
    staging = run_path / f".{FOLDER}.tmp"
    shutil.rmtree(staging, ignore_errors=True)
    planner_seed = seed + PLANNER_SEED_OFFSET
    meta = {"robot": robot, "device": device, "policy": "mpc", "seed": planner_seed}
    policy = RolloutPolicy.parse("mpc")
    recorder = TransitionRecorder(staging, {**meta, "discrete": policy.discrete_mode(discrete)})
    log.info(
        "the planner plays %d episode%s on %s to seed the replay (a few seconds each)",
        episodes,
        "" if episodes == 1 else "s",
        device,
    )
    returns: list[float] = []
    for result in run_rollout(
        robot, policy, episodes, planner_seed, discrete, device, recorder=recorder
    ):
        returns.append(result.episode_return)
        if len(returns) % REPORT_EVERY == 0 or len(returns) == episodes:
            log.info(
                "planner: %d/%d episodes, mean return %.1f",
                len(returns),
                episodes,
                float(np.mean(returns)),
            )
    staging.rename(folder)
    return folder
