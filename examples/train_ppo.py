"""The minimal stable-baselines3 PPO loop on SharedSpace-v0, with the project's features extractor.

    SHAREDSPACE_DATA=/dir/with/hbs.csv python examples/train_ppo.py --timesteps 20000

This is the loop to copy into your own experiments. The full training command, with validation-based
model selection, checkpoints and --resume, is ``python -m agents.train --help``.

It saves what an evaluation needs beside the model: ``<out>.zip`` (the model),
``<out>_vecnormalize.pkl`` (the observation statistics) and ``<out>_env.json`` (the env it was trained
on), so that ``python -m agents.evaluate --policy <out>.zip`` runs it as it was trained.
"""

from __future__ import annotations

import argparse


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=20_000)
    parser.add_argument("--n-envs", type=int, default=2, help="SubprocVecEnv workers")
    parser.add_argument("--n-steps", type=int, default=512, help="rollout length per worker")
    parser.add_argument("--forecaster", default="constant_velocity")
    parser.add_argument("--out", default="ppo_sharedspace", help="where to save the model (.zip)")
    args = parser.parse_args(argv)

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from agents.extractor import SharedSpaceExtractor
    from agents.normalize import MaskedVecNormalize
    from agents.policy import save_policy_env

    torch.set_num_threads(1)  # one thread per process: more makes PPO much slower on small machines

    # 1. vectorised envs; the "module:id" form registers the env inside each worker process
    env_id, env_config = "sharedspace_env:SharedSpace-v0", {"forecaster": args.forecaster}  # the env's default rules
    env_kwargs = {"config": {**env_config, "split": "train"}}
    venv = make_vec_env(env_id, n_envs=args.n_envs, seed=0, env_kwargs=env_kwargs,
                        vec_env_cls=SubprocVecEnv if args.n_envs > 1 else None)
    # 2. normalise observations and rewards, but leave the 0/1 masks alone
    venv = MaskedVecNormalize(venv, norm_obs=True, norm_reward=True)

    # 3. PPO with the set extractor: invariant to the order of pedestrians, ignores padded rows
    model = PPO(
        "MultiInputPolicy",
        venv,
        n_steps=args.n_steps,
        batch_size=min(256, args.n_steps * args.n_envs),
        learning_rate=3e-4,
        policy_kwargs={
            "features_extractor_class": SharedSpaceExtractor,
            "features_extractor_kwargs": {"features_dim": 128},
        },
        seed=0,
        device="cpu",
        verbose=1,
    )
    model.learn(total_timesteps=args.timesteps)  # verbose=1 logs every rollout

    # 4. save the model, the normalisation statistics and the env it was trained on
    model.save(args.out)
    venv.save(args.out + "_vecnormalize.pkl")
    save_policy_env(args.out + ".zip", env_id, "highway", env_config)  # "highway": the env's default rules
    venv.close()
    print("saved", args.out + ".zip", "(evaluate it with: python -m agents.evaluate --policy", args.out + ".zip)")


if __name__ == "__main__":
    main()
