"""``pneugym rollout``: one episode of a reach task, with an optional video and plot.

    pneugym rollout --video out/rollout.mp4 --plot out/rollout.png
    pneugym rollout --env PneuGym/ValveReach-v0 --policy constant --seed 3
    pneugym rollout --policy train/models/valvereach_ppo.zip --set fluid_model=longwave
    pneugym rollout --config models/fig4_actuator.toml --set actuator.n_bladders=6

A saved model runs on the env id and settings recorded beside it (``<model>.env.json``;
``--config``/``--set`` override single settings); an ``--env`` that differs from the recorded one is
refused, and so are spaces that differ from the model's. Prints one line: the return, the
final tip-to-target distance, and the solver work.
"""

from __future__ import annotations

from pneugym.commands._options import add_config_options, cli_settings

NAME = "rollout"
HELP = ("run one episode of a PneuGym task with a scripted or saved policy; write a video "
        "(.mp4/.gif) and a plot of pressures, tip and target")

DEFAULT_ENV = "PneuGym/BendReach-v0"
DEFAULT_POLICY = "bangbang"


def add_arguments(parser) -> None:
    parser.add_argument("--env", default=None, metavar="ID",
                        help=f"environment id (default: a saved model's recorded one, else {DEFAULT_ENV})")
    parser.add_argument("--policy", default=DEFAULT_POLICY, metavar="NAME|PATH",
                        help="random, static (= constant: the static-inverse pressure), bangbang "
                             "(fill, then hold; default), pid (static pressure plus a PID on the "
                             "bend), mpc (model-predictive, pneugym's solver as its model, from the "
                             "plant's state), mpc_estimated (the same from a state estimated "
                             "from the observation), pid_ik "
                             "(ArmReach: the PID's set point from inverse kinematics), identify "
                             "(BendReachUncertain: identify c, fill, hold) or the path "
                             "of a saved stable-baselines3 model, e.g. train/models/bendreach_ppo.zip")
    parser.add_argument("--algo", default="auto",
                        choices=("auto", "ppo", "a2c", "sac", "td3", "ddpg", "dqn"),
                        help="algorithm of a saved model (auto: the one recorded beside it, else "
                             "read from the zip)")
    parser.add_argument("--seed", type=int, default=0, help="reset seed (default 0)")
    parser.add_argument("--steps", type=int, default=None, metavar="N",
                        help="episode length in steps (default: the registration's, 120 = 6 s)")
    parser.add_argument("--video", default=None, metavar="FILE",
                        help="write the episode as a video (.mp4 or .gif, by suffix)")
    parser.add_argument("--plot", default=None, metavar="FILE",
                        help="write a plot of bladder pressures, tip and target over time")
    add_config_options(parser)


def env_settings(args) -> dict:
    """``gym.make`` keyword arguments of ``--config`` and ``--set`` (see docs/configuration.md)."""
    from pneugym.envs.settings import make_kwargs

    return make_kwargs(cli_settings(args))


def check_env_id(env_id, parameter: str = "--env") -> str:
    """``env_id`` if it is a PneuGym task (the policies and the plot need one)."""
    from pneugym.envs import ENV_IDS
    from pneugym.errors import ParameterError

    if env_id not in ENV_IDS:
        raise ParameterError(f"{parameter} must be one of {', '.join(ENV_IDS)}; got {env_id!r}")
    return env_id


def run(args) -> int:
    import gymnasium as gym
    import numpy as np

    import pneugym.envs  # noqa: F401  (registers the ids)
    from pneugym.control.policies import is_model
    from pneugym.errors import ParameterError, check_int
    from pneugym.outputs import check_suffix, prepare_output

    # Outputs are checked (folders made, writability probed) before the episode runs.
    if args.video is not None:
        from pneugym.video import VIDEO_SUFFIXES

        check_suffix(args.video, "--video", VIDEO_SUFFIXES)
        prepare_output(args.video, "--video")
    if args.plot is not None:
        check_suffix(args.plot, "--plot")
        prepare_output(args.plot, "--plot")
    seed = check_int("--seed", args.seed, low=0)
    if args.env is not None:
        check_env_id(args.env)
    if is_model(args.policy):  # a saved model: its loader (and stable-baselines3) only then
        from pneugym.sb3 import make_policy, policy_env

        env_id, make_kwargs = policy_env(args.policy, args.env, env_settings(args), DEFAULT_ENV)
    else:
        from pneugym.control.policies import make_policy

        env_id, make_kwargs = args.env or DEFAULT_ENV, dict(env_settings(args))
    if args.steps is not None:
        make_kwargs["max_episode_steps"] = check_int("--steps", args.steps, low=1)
    if args.video is not None:
        make_kwargs["render_mode"] = "rgb_array"
    try:
        env = gym.make(env_id, **make_kwargs)
    except gym.error.Error as exc:
        raise ParameterError(f"--env: {exc}") from None
    try:
        policy = make_policy(args.policy, env, args.algo)
        record = _run_episode(env, policy, seed, args.video)
    finally:
        env.close()
    length = reach_length_m(env)
    if args.plot is not None:
        _plot(record, args.plot, length)
    final = record["infos"][-1]
    work = final.get("fluid_work")  # (ArmReach's info has no solver counters)
    print(f"{env_id} policy={args.policy} seed={seed} steps={len(record['rewards'])} "
          f"return={float(np.sum(record['rewards'])):.4f} "
          f"final_distance={final['distance']:.4g} L ({final['distance'] * length * 1e3:.3g} mm)"
          + (f" solver_steps={work['steps']}" if work is not None else "")
          + (f" video={args.video}" if args.video else "")
          + (f" plot={args.plot}" if args.plot else ""))
    return 0


def reach_length_m(env) -> float:
    """The length L (m) that ``info["distance"]`` is measured in: the actuator's, or the
    whole arm's (ArmReach)."""
    unwrapped = env.unwrapped
    return float(getattr(unwrapped._core, "length_m", unwrapped.config.length_m))


def _run_episode(env, policy, seed, video_path):
    """Step one episode; frames (with a pressure panel) stream into the video writer."""
    record = {"infos": [], "rewards": []}
    p_max = env.unwrapped.config.p_max_pa

    def frames():
        obs, info = env.reset(seed=seed)
        policy.reset(seed)
        record["infos"].append(info)
        if video_path is not None:
            yield _frame(env, info, p_max, None)
        while True:
            action = policy(obs, info)
            obs, reward, terminated, truncated, info = env.step(action)
            record["rewards"].append(float(reward))
            record["infos"].append(info)
            if video_path is not None:
                yield _frame(env, info, p_max, action)
            if terminated or truncated:
                return

    if video_path is None:
        for _ in frames():
            pass
    else:
        from pneugym.outputs import atomic_output
        from pneugym.video import write_video

        with atomic_output(video_path) as tmp:
            write_video(tmp, frames(), fps=env.metadata["render_fps"])
    return record


#: what a ValveReach action does, as the video's panel shows it
VALVE_LABELS = ("valve supply", "valve hold", "valve vent")


def _frame(env, info, p_max, action):
    """The rendered chain with the pressure panel: time, and the valve position (ValveReach)
    or the inlet pressure (BendReach); an arm's bladders channel by channel, base first,
    with every inlet's pressure."""
    import gymnasium as gym
    import numpy as np

    from pneugym.video import compose_with_panel, pressure_unit

    if action is not None and isinstance(env.action_space, gym.spaces.Discrete):
        inlet = VALVE_LABELS[int(action)]
    else:
        inlet = np.asarray(info["inlet_pressure_pa"], dtype=float)
        if inlet.size > 1:  # in the panel's unit (its first line); one decimal for a pair
            _, scale = pressure_unit(p_max)
            digits = 2 if inlet.size <= 3 else 1
            inlet = ("in " if inlet.size <= 3 else "") + " ".join(f"{v / scale:.{digits}f}" for v in inlet)
        else:
            inlet = float(inlet)
    p = np.asarray(info["bladder_pressure_pa"], dtype=float).reshape(-1)
    return compose_with_panel(env.render(), p, p_max, time_s=info["time_s"], inlet=inlet)


def _plot(record, path, length_m: float) -> None:
    from pathlib import Path

    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    infos = record["infos"]
    t = np.array([i["time_s"] for i in infos])
    p = np.array([i["bladder_pressure_pa"] for i in infos]) / 1e5
    inlet = np.array([i["inlet_pressure_pa"] for i in infos]) / 1e5
    tip = np.array([i["tip_m"] for i in infos]) * 1e3
    target = np.array([i["target_m"] for i in infos]) * 1e3
    dist = np.array([i["distance"] for i in infos]) * length_m * 1e3

    fig = Figure(figsize=(8.0, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    if p.ndim == 3:
        _plot_channels(ax1, t, p, inlet, np.atleast_1d(infos[-1]["target_pressure_pa"]) / 1e5)
    else:
        _plot_bladders(ax1, t, p, inlet, infos[-1]["target_pressure_pa"] / 1e5)
    ax1.set_ylabel("gauge pressure (bar)")
    ax1.legend(loc="lower right", fontsize=8)
    ax1.grid(alpha=0.3)
    for j, name in enumerate("xy"):
        line, = ax2.plot(t, tip[:, j], lw=1.5, label=f"tip {name}")
        ax2.plot(t, target[:, j], ls="--", color=line.get_color(), lw=1.0, label=f"target {name}")
    ax2.set_ylabel("position (mm)")
    ax2.legend(loc="center right", fontsize=8)
    ax2.grid(alpha=0.3)
    ax3.plot(t, dist, color="C3")
    ax3.set_ylabel("tip-target distance (mm)")
    ax3.set_xlabel("time (s)")
    ax3.set_yscale("log" if np.all(dist > 0) else "linear")
    ax3.grid(alpha=0.3, which="both")
    fig.suptitle(f"return {np.sum(record['rewards']):.3f}, final distance {dist[-1]:.3g} mm")
    from pneugym.outputs import atomic_output

    with atomic_output(Path(path)) as tmp:
        fig.savefig(tmp, dpi=110)


def _plot_bladders(ax, t, p, inlet, target_bar) -> None:
    """One actuator: every bladder (bar; inlet side dark), its inlet and the target pressure."""
    import numpy as np
    from matplotlib import colormaps

    n = p.shape[1]
    colours = colormaps["viridis"](np.linspace(0.0, 0.9, n))
    for k in range(n):
        ax.plot(t, p[:, k], color=colours[k], lw=1.2, label=f"bladder {k + 1}" if k in (0, n - 1) else None)
    ax.plot(t, inlet, "k--", lw=1.0, label="inlet")
    ax.axhline(target_bar, color="r", ls=":", lw=1.0, label="target pressure")


def _plot_channels(ax, t, p, inlet, target_bar) -> None:
    """An arm: each channel's mean bladder pressure (bar) and inlet (dashed), each segment's
    target pressure (dotted; net, p_a - p_b, for an antagonistic pair)."""
    channels, segments = p.shape[1], target_bar.size
    sides = channels // segments
    for j in range(channels):
        colour = f"C{j}"
        name = f"segment {j // sides + 1}" + ("ab"[j % sides] if sides == 2 else "")
        ax.plot(t, p[:, j].mean(axis=1), color=colour, lw=1.4, label=f"{name} mean")
        ax.plot(t, inlet[:, j], color=colour, ls="--", lw=0.9)
    for k, value in enumerate(target_bar):
        ax.axhline(value, color=f"C{k * sides}", ls=":", lw=1.0)
    ax.plot([], [], "k--", lw=0.9, label="inlets")
    ax.plot([], [], "k:", lw=1.0, label="target pressures")
