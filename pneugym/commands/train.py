"""``pneugym train``: train a stable-baselines3 agent from a config file.

    pneugym train --config bendreach_ppo                     # a shipped config, by name
    pneugym train --config train/configs/smoke.json --set total_timesteps=512
    pneugym train --config my_run.json --set env.p_max_pa=2e5 --set output=runs/mine.zip

The config keys, their defaults and the outputs are :mod:`pneugym.training`'s (docs/training.md).
"""

NAME = "train"
HELP = "train an SB3 agent on a PneuGym task from a JSON/TOML config; write the model and its record"


def add_arguments(p) -> None:
    p.add_argument("--config", required=True, metavar="FILE|NAME",
                   help="training config (JSON, TOML, or an RL Zoo hyperparameter file ppo.yml): a path, "
                        "or the name of a shipped one (bendreach_ppo, track_sac, ...; train/configs/ in a clone)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (repeatable), e.g. --set total_timesteps=2e5 --set seed=1; "
                        "actuator.X, gas.X, env.X and arm.X set one env setting")
    p.add_argument("--force", action="store_true",
                   help="allow the run to overwrite a shipped agent (the config's output)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    import json
    import signal

    from pneugym.training import check_output, load_config, train

    overrides = list(args.overrides) + (["progress_bar=False"] if args.no_progress else [])
    cfg = load_config(args.config, overrides)
    check_output(cfg, args.force)
    summary = train(cfg)
    print(json.dumps(summary, indent=1))
    stopped = summary["stopped_by_signal"]
    # a run stopped by a signal kept its work, but did not finish: a scheduler must see that
    return 128 + signal.Signals[stopped].value if stopped else 0
