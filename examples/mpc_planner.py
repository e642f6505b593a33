"""Run the pendulum's sampling planner (MPC) on the twin and print what it scores.

The planner (``robotkit.control.mpc``) plans every 60 ms on the twin's own MuJoCo model, from
the observation the board reports, through the MCU's filter and the link's latency; near the
upright the kit's LQR balances. ``--model`` picks the twin it plans on (a fitted one,
``twin://my-robot.toml`` from ``robotkit identify``), ``--device`` the robot it controls::

    python examples/mpc_planner.py [--episodes 3] [--model twin://my-robot.toml] \\
        [--device mqtt://127.0.0.1:1883/pendulum-01]
"""

from __future__ import annotations

import argparse

from robotkit.robots.pendulum import PENDULUM
from robotkit.rollout import PlanningTime, RolloutPolicy, run_rollout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="twin")
    parser.add_argument("--model", default=None)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=100)
    args = parser.parse_args()
    policy = RolloutPolicy.parse("mpc", model=args.model)
    results = []
    for result in run_rollout("pendulum", policy, args.episodes, args.seed, device=args.device):
        results.append(result)
        print(
            f"episode {result.episode}: return {result.episode_return:9.1f}, "
            f"upright from step {result.upright_from}"
        )
    print(f"mean {sum(r.episode_return for r in results) / len(results):.1f}")
    planning = PlanningTime.of(results, PENDULUM.control_period_s)
    if planning is not None:
        print(planning.describe())


if __name__ == "__main__":
    main()
