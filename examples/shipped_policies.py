"""The policies that ship inside the kit: what each card says, then one episode of each on
its twin, in onnxruntime only (no torch).

    python examples/shipped_policies.py

The same as ``robotkit run pendulum-r-td3 --episodes 1`` for every name the kit ships. A card
holds the policy's score on the plain twin and on every other twin preset
(``twin://hardware``, ``twin://randomized``, ...), so you can see what it does on a robot
that differs from the twin before you put it on one.
"""

from __future__ import annotations

from robotkit.rollout import score_episodes
from robotkit.runtime.shipped import load_shipped, shipped_names


def main() -> None:
    for name in shipped_names():
        policy = load_shipped(name)
        print(policy.summary())
        print(f"  trained with: {policy.card['trained_with']}")
        for device, score in policy.preset_scores.items():
            walked = score.get("mean_distance_m")
            distance = f", {walked:.2f} m an episode" if walked is not None else ""
            print(f"  {device:<20} {score['mean']:9.1f} ± {score['std']:.1f}{distance}")
        (episode,) = score_episodes(policy.onnx_path, seed=policy.score["seed"], episodes=1)
        print(f"  one episode now, on twin: return {episode.episode_return:.1f}")


if __name__ == "__main__":
    main()
