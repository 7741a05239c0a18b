"""``pneugym baselines``: the scripted baselines' tuning protocol.

    pneugym baselines tune --env PneuGym/Track-v0 --policy pid --evaluations 240 \\
        --episodes 32 --json train/results/tuning_track_pid.json
    pneugym baselines tune --env PneuGym/BendReachUncertain-v0 --policy identify \\
        --json train/results/tuning_bend_uncertain_identify.json

The protocol (space, score on the tuning seeds, optimiser) is
:mod:`pneugym.control.tuning`'s (docs/benchmark.md). Prints one JSON line per evaluation,
then the best; ``--json`` keeps the whole run.
"""

NAME = "baselines"
HELP = "tune a scripted baseline (pid, identify, ValveReach's relay) on the tuning seeds by one protocol"


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    t = sub.add_parser("tune", help="continuous search of a baseline's parameters on the tuning seeds",
                       description="Bounded Nelder-Mead from several starts; score: the mean "
                                   "return over the first EPISODES tuning seeds (pneugym.seeds.TUNING)")
    t.add_argument("--env", required=True, metavar="ID", help="BendReach, BendReachUncertain, Track (regulator: "
                   "pid, identify) or ValveReach (pid: the relay PID and its band)")
    t.add_argument("--policy", default="pid", help="pid (PID + lead feed-forward, filtered D) or "
                   "identify (BendReach with c unknown: identify-then-act); default pid")
    t.add_argument("--evaluations", type=int, default=200, metavar="N",
                   help="objective calls in all (default 200)")
    t.add_argument("--episodes", type=int, default=32, metavar="K",
                   help="tuning episodes per evaluation (default 32)")
    t.add_argument("--starts", type=int, default=4, help="Nelder-Mead starts (default 4: the "
                   "shipped parameters and 3 drawn points)")
    t.add_argument("--json", default=None, metavar="OUT", help="write the run (best, every evaluation)")
    t.add_argument("--quiet", action="store_true", help="print only the best")


def run(args) -> int:
    import json

    import gymnasium as gym

    import pneugym.envs  # noqa: F401
    from pneugym.commands.rollout import check_env_id
    from pneugym.control.tuning import tune
    from pneugym.outputs import prepare_output, write_text

    check_env_id(args.env)
    if args.json is not None:
        prepare_output(args.json, "--json")
    env = gym.make(args.env)
    try:
        log = None if args.quiet else (lambda row: print(json.dumps(row), flush=True))
        result = tune(env, args.policy, args.evaluations, args.episodes, args.starts, log)
    finally:
        env.close()
    result["env"] = args.env
    print("best:", json.dumps(result["best"]))
    if args.json is not None:
        write_text(args.json, json.dumps(result, indent=1))
    return 0
