"""``pneugym baselines``: the scripted baselines' tuning protocol.

    pneugym baselines tune --env PneuGym/Track-v0 --policy pid --evaluations 240 \\
        --episodes 32 --json train/results/tuning_track_pid.json
    pneugym baselines tune --env PneuGym/BendReachUncertain-v0 --policy identify \\
        --json train/results/tuning_bend_uncertain_identify.json
    pneugym baselines tune --env PneuGym/Robot-v0 --robot robot_tank_arm.toml --policy relay \\
        --json train/results/tuning_tank_arm_relay.json

    pneugym baselines report                 # rewrite docs/benchmark.md's tables
    pneugym baselines report --check         # exit 1 if the page is not what they give

The protocol (space, score on the tuning seeds, optimiser) is
:mod:`pneugym.control.tuning`'s (docs/benchmark.md); a valve-driven ``PneuGym/Robot-v0``'s
relays and schedule (:mod:`pneugym.control.valves`, docs/network_task.md) follow the same
protocol over one batched env of the tuning episodes. Prints one JSON line per evaluation,
then the best; ``--json`` keeps the whole run. ``report`` writes the tables of the page from
the saved per-episode records (:mod:`pneugym.experiments.benchmark_report`).
"""

NAME = "baselines"
HELP = ("tune a scripted baseline (pid, identify, ValveReach's relay, ArmReach's pid_ik, a valve "
        "Robot-v0's relays and schedule) on the tuning seeds by one protocol")


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    t = sub.add_parser("tune", help="continuous search of a baseline's parameters on the tuning seeds",
                       description="Bounded Nelder-Mead from several starts; score: the mean "
                                   "return over the first EPISODES tuning seeds (pneugym.seeds.TUNING)")
    t.add_argument("--env", required=True, metavar="ID", help="BendReach, BendReachUncertain, Track (regulator: "
                   "pid, identify), ValveReach (pid: the relay PID and its band) or ArmReach (pid_ik)")
    t.add_argument("--policy", default="pid", help="pid (PID + lead feed-forward, filtered D) or "
                   "identify (BendReach with c unknown: identify-then-act) or pid_ik (ArmReach: "
                   "PID on the inverse-kinematics feed-forward) or, on PneuGym/Robot-v0, relay, "
                   "relay_seq, relay_hys or schedule (3/2 valves); default pid")
    t.add_argument("--robot", default=None, metavar="FILE",
                   help="PneuGym/Robot-v0's robot file (a path or a shipped name, e.g. robot_tank_arm.toml)")
    t.add_argument("--evaluations", type=int, default=200, metavar="N",
                   help="objective calls in all (default 200)")
    t.add_argument("--episodes", type=int, default=32, metavar="K",
                   help="tuning episodes per evaluation (default 32)")
    t.add_argument("--starts", type=int, default=4, help="Nelder-Mead starts (default 4: the "
                   "shipped parameters and 3 drawn points)")
    t.add_argument("--json", default=None, metavar="OUT", help="write the run (best, every evaluation)")
    t.add_argument("--quiet", action="store_true", help="print only the best")
    r = sub.add_parser("report", help="write docs/benchmark.md's tables from the saved per-episode records",
                       description="Best agent, best non-privileged baseline, privileged MPC, "
                                   "paired mean +- 95 % CI, median, wins and verdict per task, "
                                   "between the page's '<!-- report: NAME -->' markers")
    r.add_argument("--results", default="train/results", metavar="DIR",
                   help="folder of the train/evaluate.py JSON files (default train/results)")
    r.add_argument("--page", default="docs/benchmark.md", metavar="FILE",
                   help="the page to write (default docs/benchmark.md)")
    r.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 if the page differs from what the records give")


def run(args) -> int:
    if args.action == "report":
        return _report(args)
    import json

    import gymnasium as gym

    import pneugym.envs  # noqa: F401
    from pneugym.commands.rollout import check_env_id
    from pneugym.control.tuning import tune
    from pneugym.errors import ParameterError
    from pneugym.outputs import prepare_output, write_text

    check_env_id(args.env)
    if args.json is not None:
        prepare_output(args.json, "--json")
    log = None if args.quiet else (lambda row: print(json.dumps(row), flush=True))
    if args.env.startswith("PneuGym/Robot-"):
        result = _tune_robot(args, log)
    else:
        if args.robot is not None:
            raise ParameterError(f"--robot is for PneuGym/Robot-v0, not {args.env}")
        env = gym.make(args.env)
        try:
            result = tune(env, args.policy, args.evaluations, args.episodes, args.starts, log)
        finally:
            env.close()
    result["env"] = args.env
    print("best:", json.dumps(result["best"]))
    if args.json is not None:
        write_text(args.json, json.dumps(result, indent=1))
    return 0


def _tune_robot(args, log) -> dict:
    """The protocol on a valve-driven Robot-v0: one vector env of the tuning episodes."""
    import gymnasium as gym

    from pneugym.control.valves import VALVE_POLICIES, tune_valves
    from pneugym.errors import ParameterError, check_choice, check_int

    if args.robot is None:
        raise ParameterError(f"{args.env} needs --robot FILE (its robot file)")
    policy = check_choice("--policy", args.policy, VALVE_POLICIES)
    episodes = check_int("--episodes", args.episodes, 1, 1024)
    venv = gym.make_vec(args.env, num_envs=episodes, vectorization_mode="vector_entry_point", robot=args.robot)
    try:
        result = tune_valves(venv, policy, evaluations=check_int("--evaluations", args.evaluations, 1, 100_000),
                             starts=check_int("--starts", args.starts, 1, 100), log=log)
    finally:
        venv.close()
    return result | {"policy": policy, "robot": args.robot, "episodes": episodes}


def _report(args) -> int:
    import sys

    from pneugym.experiments.benchmark_report import report

    same = report(args.page, args.results, check=args.check)
    if args.check and not same:
        print(f"{args.page}: its tables differ from what {args.results} gives "
              f"(run pneugym baselines report)", file=sys.stderr)
        return 1
    print(f"{args.page}: {'up to date' if same else 'tables written'}")
    return 0
