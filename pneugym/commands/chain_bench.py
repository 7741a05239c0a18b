"""``pneugym chain-bench``: throughput of the MuJoCo chain (kinematic updates, dynamic settling,
render fps), as reported in the chain layer's notes.  Importable: :func:`measure`."""

from __future__ import annotations

NAME = "chain-bench"
HELP = "measure kinematic updates/s, dynamic settling time and render fps of the chain"

#: Bounds (checked before any model is built): a benchmark that runs for hours or builds a
#: model of 10^5 bodies measures nothing useful.
MAX_LINKS = 1000
MAX_UPDATES = 1_000_000
MAX_FRAMES = 10_000
MAX_RENDER_SIDE = 4096


def add_arguments(parser) -> None:
    parser.add_argument("--links", type=int, default=30, help=f"number of links, 1..{MAX_LINKS} (default 30)")
    parser.add_argument("--length", type=float, default=0.1,
                        help="chain length in m (default 0.1)")
    parser.add_argument("--updates", type=int, default=50_000,
                        help=f"kinematic updates to time, 1..{MAX_UPDATES} (default 50000)")
    parser.add_argument("--sizes", default="160x120,320x240,640x480",
                        help="render sizes WxH, comma separated ('' to skip rendering)")
    parser.add_argument("--frames", type=int, default=60,
                        help=f"frames timed per size, 1..{MAX_FRAMES} (default 60)")


def measure(links=30, length=0.1, updates=50_000, sizes=((160, 120), (320, 240)), frames=60):
    """dict of the measured numbers (see ``pneugym chain-bench --help``)."""
    import time

    import mujoco
    import numpy as np

    from pneugym.chain import ChainScene
    from pneugym.errors import check_int, check_positive
    from pneugym.mechanics import Mechanics

    links = check_int("links", links, 1, MAX_LINKS)
    updates = check_int("updates", updates, 1, MAX_UPDATES)
    frames = check_int("frames", frames, 1, MAX_FRAMES)
    length = check_positive("length", length, "m")
    for w, h in sizes:
        check_int("render width", w, 16, MAX_RENDER_SIDE)
        check_int("render height", h, 16, MAX_RENDER_SIDE)
    mech = Mechanics(links, length / links)
    p = np.linspace(2e5, 0.5e5, links)
    q = mech.joint_angles(p)
    out = {"links": links}

    scene = ChainScene(n_links=links, link_length_m=length / links)
    m, d = scene.model, scene.data
    t = time.perf_counter()
    for _ in range(updates):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
    out["raw_qpos_kinematics_per_s"] = updates / (time.perf_counter() - t)
    t = time.perf_counter()
    for _ in range(updates):
        scene.set_targets(q)
        scene.advance()
    out["scene_updates_per_s"] = updates / (time.perf_counter() - t)
    t = time.perf_counter()
    for _ in range(updates // 5):
        scene.set_targets(mech.joint_angles(p))
        scene.advance()
        scene.tip_position()
    out["pressure_to_tip_per_s"] = updates // 5 / (time.perf_counter() - t)

    dyn = ChainScene(n_links=links, link_length_m=length / links, mode="dynamic")
    dyn.set_targets(q)
    target = np.array(mech.tip_pose(p)[:2])
    settle, steps = None, round(2.0 / dyn.timestep_s)
    t = time.perf_counter()
    for k in range(steps):
        dyn.advance(dyn.timestep_s)
        err = np.linalg.norm(dyn.tip_position() - target) / (length / links)
        if err >= 0.01:
            settle = None
        elif settle is None:
            settle = (k + 1) * dyn.timestep_s
    out["dynamic_steps_per_s"] = steps / (time.perf_counter() - t)
    out["dynamic_settle_s_to_1pct_link"] = settle

    scene.set_pressure_colors(p, 2e5)
    for w, h in sizes:
        scene.render(w, h)  # context + first frame outside the timing
        t = time.perf_counter()
        for _ in range(frames):
            scene.render(w, h)
        out[f"render_fps_{w}x{h}"] = frames / (time.perf_counter() - t)
    scene.close()
    return out


def parse_sizes(text: str) -> tuple:
    """'160x120,320x240' -> ((160, 120), (320, 240)); '' -> () (no rendering)."""
    from pneugym.errors import ParameterError

    sizes = []
    for item in filter(None, (s.strip() for s in text.split(","))):
        w, sep, h = item.lower().partition("x")
        try:
            if not sep:
                raise ValueError
            sizes.append((int(w), int(h)))
        except ValueError:
            raise ParameterError(f"--sizes must be WxH items, e.g. 320x240, got {item!r}") from None
    return tuple(sizes)


def run(args) -> int:
    results = measure(args.links, args.length, args.updates, parse_sizes(args.sizes), args.frames)
    for key, value in results.items():
        print(f"{key:32s} {value:.4g}" if isinstance(value, float) else f"{key:32s} {value}")
    return 0
