"""Train a stable-baselines3 agent from a config file: the same as ``pneugym train``.

    python train/train.py --config train/configs/bendreach_ppo.json
    python train/train.py --config train/configs/smoke.json --set total_timesteps=512

The config keys and outputs are documented in :mod:`pneugym.training` and docs/training.md.
"""

import sys

from pneugym.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))
