"""PneuGym/Robot-v0: a robot file (network + MJCF or the built-in chain) as an environment."""

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
import tomllib
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from pneugym.envs.robot import RobotActions, RobotEnv, RobotVectorEnv
from pneugym.envs.robot_file import Drive, load_robot
from pneugym.errors import ParameterError
from pneugym.resources import shipped

ROBOT = "PneuGym/Robot-v0"
ARM = "robot_arm.toml"
CHAIN = "robot_chain.toml"


def arm_table(**changes) -> dict:
    """The shipped arm's table with absolute paths (a table's paths are relative to the cwd)."""
    data = tomllib.loads(shipped("model", ARM).read_text())
    data["network"] = str(shipped("model", "robot_arm_network.toml"))
    data["mjcf"] = str(shipped("model", "robot_arm.xml"))
    data.update(changes)
    return data


def chain_table(**changes) -> dict:
    data = tomllib.loads(shipped("model", CHAIN).read_text())
    data.update(changes)
    return data


#: A short chain behind a regulator alone: holding the target pressure reaches the target.
def regulator_chain(**changes) -> dict:
    net = {"components": [
        {"type": "regulator", "name": "reg", "set_pressure_pa": 0.0, "lag_s": 0.0},
        {"type": "node", "name": "inlet"},
        {"type": "actuator", "name": "act", "bladder": {"length": 0.03, "n_bladders": 3}},
        {"type": "pressure_sensor", "name": "p_end", "at": "act"}],
        "connections": [{"port": "reg.out", "node": "inlet"}, {"port": "act.inlet", "node": "inlet"}]}
    data = {"network": net, "episode_steps": 40, "drive": [{"component": "reg", "low_pa": 0.0, "high_pa": 1e5}],
            "actuators": [{"name": "act", "compliance_rad_per_pa": 2e-6}],
            "task": {"target": {"kind": "pressures", "low_pa": 2e4, "high_pa": 8e4}, "tolerance_m": 5e-4}}
    data.update(changes)
    return data


def rollout(env, seed, steps, action_seed=0):
    obs, info = env.reset(seed=seed)
    space = env.action_space
    space.seed(action_seed)
    out = [(obs, 0.0, False, info)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(space.sample())
        out.append((obs, reward, truncated, info))
    return out


# -- checkers ---------------------------------------------------------------------------
@pytest.mark.parametrize("robot", [ARM, CHAIN, "valves"])
def test_both_checkers_pass_with_no_warnings(robot, no_warnings):
    if robot == "valves":  # MultiDiscrete: two valves, no regulator drive
        robot = arm_table(drive=[{"component": "valve_shoulder"}, {"component": "valve_elbow"}])
    env = gym.make(ROBOT, robot=robot)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in no_warnings] == []


def test_spaces_of_the_drives():
    assert gym.make(ROBOT, robot=CHAIN).action_space == gym.spaces.Discrete(3)
    env = gym.make(ROBOT, robot=arm_table(drive=[{"component": "valve_shoulder"},
                                                 {"component": "valve_elbow", "positions": ["supply", "vent"]}]))
    assert env.action_space == gym.spaces.MultiDiscrete([3, 2])
    arm = gym.make(ROBOT)  # the default robot: the shipped arm
    assert arm.action_space == gym.spaces.Box(-1, 1, (3,), np.float32)
    assert arm.observation_space.shape == (3 + 3 + 3 + 3 + 1,)
    assert arm.unwrapped.dt == 0.05 and arm.metadata["render_fps"] == 20


def test_box_entries_bin_the_valve_positions_and_scale_the_pressures():
    acts = RobotActions([Drive("reg", "pressure", low_pa=1e4, high_pa=5e4), Drive("v", "valve",
                                                                                 positions=("supply", "hold", "vent"))])
    values = acts.check_action(np.array([[-1.0, -1.0], [0.0, -0.34], [1.0, 0.0], [0.5, 1.0], [9.0, 0.34]]), 5)
    np.testing.assert_allclose(values[:, 0], [1e4, 3e4, 5e4, 4e4, 5e4])
    assert values[:, 1].tolist() == [0, 0, 1, 2, 2]
    levels = RobotActions([Drive("reg", "pressure", low_pa=0.0, high_pa=1e5, levels=5)])
    assert levels.action_space() == gym.spaces.Discrete(5)
    np.testing.assert_allclose(levels.check_action(np.int64(3), None)[0], [7.5e4])


def test_the_stepper_gets_the_decoded_actions():
    env = gym.make(ROBOT).unwrapped
    env.reset(seed=0)
    env.step(np.array([0.5, -0.9, 0.9], np.float32))
    st = env.core.stepper
    assert st.positions() == {"valve_shoulder": ["supply"], "valve_elbow": ["vent"]}
    assert st.set_points()["regulator"][0] == pytest.approx(0.75e5)


@pytest.mark.parametrize("action", [1.0, np.float32(2), 3, -1, np.array([1, 1])])
def test_a_bad_discrete_action_is_refused(action):
    env = gym.make(ROBOT, robot=CHAIN)
    env.reset(seed=0)
    with pytest.raises(ParameterError, match="action"):
        env.step(action)


# -- determinism, vector == single -------------------------------------------------------
def test_deterministic_under_a_seed_and_seeds_differ():
    env = gym.make(ROBOT)
    a, b = rollout(env, 3, 20), rollout(env, 3, 20)
    for (oa, ra, _, ia), (ob, rb, _, ib) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb and ia["domain_factors"] == ib["domain_factors"]
    c = rollout(env, 4, 1)
    assert not np.array_equal(a[0][0], c[0][0])


@pytest.mark.parametrize("robot", [ARM, CHAIN])
def test_vector_env_equals_single_envs_bit_for_bit(robot):
    b, steps = 3, 8
    short = {"episode_steps": steps}
    venv = gym.make_vec(ROBOT, num_envs=b, robot=robot, **short)
    assert isinstance(venv.unwrapped, RobotVectorEnv) and venv.unwrapped.max_episode_steps == steps
    singles = [gym.make(ROBOT, robot=robot, **short) for _ in range(b)]
    rng = np.random.default_rng(0)
    space = singles[0].action_space
    space.seed(1)
    actions = [np.stack([space.sample() for _ in range(b)]) for _ in range(steps + 2)]
    vobs, vinfo = venv.reset(seed=10)
    for i, env in enumerate(singles):
        obs, info = env.reset(seed=10 + i)
        np.testing.assert_array_equal(vobs[i], obs)
        np.testing.assert_array_equal(vinfo["target_m"][i], info["target_m"])
    for t, act in enumerate(actions):
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(act)
        for i, env in enumerate(singles):
            if t == steps:  # next-step autoreset: the reset observation of the next seed's generator
                obs, info = env.reset()
                np.testing.assert_array_equal(vobs[i], obs)
                assert vrew[i] == 0.0
                continue
            obs, rew, term, trunc, info = env.step(act[i])
            np.testing.assert_array_equal(vobs[i], obs)
            assert vrew[i] == rew and vtrunc[i] == trunc and not term
            assert vinfo["reward_distance"][i] == info["reward_distance"]
            for name, value in info["sensors"].items():
                assert vinfo["sensors"][name][i] == value
        assert vtrunc.all() == (t == steps - 1)
    del rng
    venv.close()


# -- rewards, success, rendering, state ---------------------------------------------------
def test_reward_terms_sum_to_the_reward_and_holding_the_target_pressure_succeeds():
    env = gym.make(ROBOT, robot=regulator_chain())
    obs, info = env.reset(seed=5)
    p = info["target_pressure_pa"][0]
    assert not info["is_success"]
    action = np.array([2 * p / 1e5 - 1], np.float32)
    for _ in range(40):
        obs, reward, terminated, truncated, info = env.step(action)
        assert reward == info["reward_distance"] + info["reward_gas"]
        assert info["reward_distance"] == pytest.approx(-info["distance_m"] / env.unwrapped.robot.scale_m)
        assert info["reward_gas"] <= 0.0
    assert truncated and info["is_success"], info["distance_m"]
    assert info["distance_m"] < 5e-4


def test_gas_term_counts_what_the_sources_deliver():
    env = gym.make(ROBOT, robot=CHAIN, task={"gas_weight": 1.0})
    env.reset(seed=0)
    _, _, _, _, info = env.step(0)  # supply
    assert info["reward_gas"] < 0 and info["gas_drawn_pa_m3"] > 0
    core = env.unwrapped.core
    assert info["reward_gas"] == pytest.approx(-info["gas_drawn_pa_m3"] / core.fill)
    _, _, _, _, info = env.step(2)  # vent: the source delivers nothing
    assert info["reward_gas"] == 0.0


@pytest.mark.parametrize("robot,size", [(ARM, (320, 320, 3)), (CHAIN, (480, 480, 3))])
def test_rgb_array_frames(robot, size):
    env = gym.make(ROBOT, robot=robot, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(10):
        env.step(np.array([1, -1, -1], np.float32) if robot == ARM else 0)  # supply
    frame = env.render()
    assert frame.shape == size and frame.dtype == np.uint8
    assert frame.std() > 0 and not np.array_equal(first, frame)  # the arm moved
    env.close()
    venv = gym.make_vec(ROBOT, num_envs=2, robot=robot, render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == size
    venv.close()


def test_get_state_set_state_continue_bit_for_bit_and_bad_states_are_refused():
    env = gym.make(ROBOT).unwrapped
    env.reset(seed=2)
    for a in ([1, 1, -1], [0.2, 0, 1]):
        env.step(np.array(a, np.float32))
    state = copy.deepcopy(env.get_state())
    go = [env.step(np.array([0.6, 0.9, 0.9], np.float32)) for _ in range(3)]
    other = gym.make(ROBOT).unwrapped
    other.reset(seed=9)
    other.set_state(state)
    again = [other.step(np.array([0.6, 0.9, 0.9], np.float32)) for _ in range(3)]
    for x, y in zip(go, again):
        np.testing.assert_array_equal(x[0], y[0])
        assert x[1] == y[1]
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.step(np.zeros(3, np.float32))[0], env.step(np.zeros(3, np.float32))[0])
    bad = copy.deepcopy(state)
    bad["core"]["factors"][0, 0] = 50.0  # outside the randomize range
    with pytest.raises(ParameterError, match="factor"):
        other.set_state(bad)
    bad = copy.deepcopy(state)
    bad["core"]["site"] = np.zeros(2)
    with pytest.raises(ParameterError, match="site"):
        other.set_state(bad)


def test_randomize_draws_factors_per_episode_within_their_ranges():
    venv = gym.make_vec(ROBOT, num_envs=4)
    _, info = venv.reset(seed=0)
    flow = info["domain_factors"]["regulator.max_flow"]
    assert ((flow >= 0.5) & (flow <= 2.0)).all() and len(set(flow)) == 4
    core = venv.unwrapped.core
    assert [n.components["regulator"].max_flow for n in core.stepper.networks] == pytest.approx(100 * flow)
    venv.close()


def test_overrides_and_unknown_settings():
    env = gym.make(ROBOT, robot=CHAIN, episode_steps=3)
    env.reset(seed=0)
    assert [env.step(1)[3] for _ in range(3)] == [False, False, True]
    # a top-level field of the file is a setting: here today's one-valve network (no sensors)
    env = gym.make(ROBOT, robot=CHAIN, network="network_single.toml")
    assert env.observation_space.shape == (3 + 3 + 1,)
    with pytest.raises(ParameterError, match="unknown setting 'fluid_model'"):
        gym.make(ROBOT, fluid_model="longwave")


# -- bad files are refused, naming the field ---------------------------------------------
BAD = [
    (lambda: arm_table(colour="red"), "unknown field 'colour'"),
    (lambda: arm_table(task={"site": "tip", "tolerence_m": 1e-3}), "task: unknown field 'tolerence_m'"),
    (lambda: arm_table(control_period_s=0.0), r"control_period_s must be in \[0.001, 10\] s"),
    (lambda: arm_table(episode_steps=0), "episode_steps must be an integer"),
    (lambda: arm_table(drive=[{"component": "regulator", "low_pa": 5e4, "high_pa": 1e4}]),
     r"drive\[0\] \(regulator 'regulator'\).high_pa must be in"),
    (lambda: arm_table(drive=[{"component": "valve_wrist"}]), r"drive\[0\].component: 'valve_wrist' is no such"),
    (lambda: arm_table(drive=[{"component": "supply_line"}]), "a tube, which cannot be driven"),
    (lambda: arm_table(drive=[{"component": "valve_elbow", "positions": ["supply", "open"]}]),
     r"positions\[1\] must be one of supply, hold, vent"),
    (lambda: arm_table(actuators=[{"name": "wrist", "joints": ["s0", "s1", "s2"]}]),
     r"actuators\[0\].name: the network has no actuator 'wrist'"),
    (lambda: arm_table(actuators=[{"name": "shoulder", "joints": ["s0", "s1"]}]),
     r"actuators\[0\].joints must list 3 joint names"),
    (lambda: arm_table(actuators=[{"name": "shoulder", "joints": ["s0", "s1", "x9"]}]),
     r"actuators\[0\].joints: robot_arm.xml has no joint 'x9'"),
    (lambda: arm_table(observe={"sensors": ["p_wrist"]}), r"observe.sensors\[0\]: the network has no sensor 'p_wrist'"),
    (lambda: arm_table(task={"site": "hand"}), "task.site: the model has no site 'hand'"),
    (lambda: arm_table(randomize={"regulator.colour": [1, 2]}), "not a number field"),
    (lambda: arm_table(randomize={"compliance": [2, 1]}), "low must be <= high"),
    (lambda: arm_table(randomize={"compliance": [0.001, 1]}), r"compliance\[0\] must be in \[0.01, 100\]"),
    (lambda: arm_table(task={"site": "tip", "target": {"kind": "box", "low_m": [0, 0, 0]}}), "missing field 'high_m'"),
    (lambda: chain_table(actuators=[{"name": "actuator", "joints": ["a"]}]), "joints need an mjcf file"),
    (lambda: arm_table(network="no_such_network.toml"), "network: no file 'no_such_network.toml'"),
    (lambda: arm_table(drive=[{"component": "valve_elbow"}] * 33), "at most 32"),
]


@pytest.mark.parametrize("make_table,message", BAD, ids=[m for _, m in BAD])
def test_bad_robot_tables_are_refused_naming_the_field(make_table, message):
    with pytest.raises(ParameterError, match=message):
        gym.make(ROBOT, robot=make_table())


def test_a_bad_file_is_named_with_the_field(tmp_path):
    text = shipped("model", CHAIN).read_text().replace("episode_steps = 120", "episode_steps = 120\nepisodes = 3")
    path = tmp_path / "my_robot.toml"
    path.write_text(text)
    with pytest.raises(ParameterError, match=r"my_robot.toml: the robot file: unknown field 'episodes'"):
        load_robot(path)
    with pytest.raises(ParameterError, match="robot file .*nothing.toml.* does not exist"):
        load_robot(tmp_path / "nothing.toml")


def test_a_robot_file_finds_its_network_and_mjcf_beside_it(tmp_path):
    for name in ("robot_arm.toml", "robot_arm_network.toml", "robot_arm.xml"):
        (tmp_path / name).write_text(shipped("model", name).read_text())
    text = (tmp_path / "robot_arm.toml").read_text().replace('network = "robot_arm_network.toml"',
                                                           'network = "my_net.toml"')
    (tmp_path / "robot_arm_network.toml").rename(tmp_path / "my_net.toml")
    (tmp_path / "mine.toml").write_text(text)
    robot = load_robot(tmp_path / "mine.toml")
    assert robot.mjcf == tmp_path / "robot_arm.xml"
    assert RobotEnv(robot=robot).action_space.shape == (3,)
