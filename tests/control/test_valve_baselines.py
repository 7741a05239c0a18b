"""The tank-fed arm (robot_tank_arm.toml) and its valve baselines (pneugym.control.valves)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from pneugym.control.policies import make_policy
from pneugym.control.valves import HOLD, SUPPLY, VENT, ArmInverse, ValveRelay, make_valve_policy, rollout
from pneugym.errors import ParameterError

ROBOT = "PneuGym/Robot-v0"
TANK_ARM = "robot_tank_arm.toml"


@pytest.fixture
def no_warnings():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield caught


@pytest.fixture(scope="module")
def env():
    e = gym.make(ROBOT, robot=TANK_ARM)
    yield e
    e.close()


def test_the_task_file_loads_with_valves_only_and_both_checkers_pass(no_warnings):
    env = gym.make(ROBOT, robot=TANK_ARM)
    assert env.action_space == gym.spaces.MultiDiscrete([3, 3])
    assert env.unwrapped.core.sensor_names[:2] == ["p_tank", "p_manifold"]
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in no_warnings] == []


def test_the_tank_only_falls_and_its_gas_is_charged(env):
    obs, info = env.reset(seed=1)
    tank = [info["sensors"]["p_tank"]]
    gas = 0.0
    for action in [[0, 0]] * 10 + [[2, 2]] * 10 + [[0, 0]] * 5:
        _, _, _, _, info = env.step(np.array(action))
        tank.append(info["sensors"]["p_tank"])
        gas += info["reward_gas"]
    assert np.all(np.diff(tank) <= 1e-6)            # no compressor: vented gas is gone
    assert tank[-1] < 0.9 * tank[0]
    core = env.unwrapped.core
    # what the tank gave, in fills of the network (gas_weight 1)
    assert -gas == pytest.approx(info["gas_drawn_pa_m3"] / core.fill, rel=1e-9)
    assert info["gas_drawn_pa_m3"] > 0


def test_both_valves_on_supply_pull_the_manifold_down(env):
    def manifold(action):
        env.reset(seed=3)
        for _ in range(4):
            _, _, _, _, info = env.step(np.array(action))
        return info["sensors"]["p_manifold"], info["sensors"]["p_tank"]
    both, tank = manifold([0, 0])
    one, _ = manifold([0, 1])
    assert tank - both > 5e3 and one - both > 3e3   # Pa: the line is a real restriction


def test_the_inverse_kinematics_recovers_the_target_pressures(env):
    obs, info = env.reset(seed=4)
    p = ArmInverse(env).solve(info["target_m"][None], iterations=36)[0]
    f = info["domain_factors"]["compliance"]
    np.testing.assert_allclose(p, f * info["target_pressure_pa"], rtol=1e-3)


def test_the_relay_supplies_below_the_band_vents_above_and_holds_inside(env):
    obs, info = env.reset(seed=5)
    relay = ValveRelay(env, {"band": 2e3, "vent_band": 4e3, "lead_0": 0.0, "lead_1": 0.0})
    relay.reset(5)
    assert list(relay(obs, info)) == [SUPPLY, SUPPLY]   # at rest, every target is above
    lay, target = relay.layout, relay.target_eq[0]
    for offset, want in ((-3e3, SUPPLY), (0.0, HOLD), (3e3, HOLD), (5e3, VENT)):
        tip = relay.inverse.forward((target + offset)[None])[0]
        o = obs.copy()
        o[lay.site] = tip / lay.scale_m
        relay.prev = None
        assert list(relay(o, info)) == [want, want], offset


def test_the_sequenced_relay_supplies_one_actuator_at_a_time(env):
    obs, info = env.reset(seed=5)
    seq = make_policy("relay_seq", env)
    seq.reset(5)
    assert sorted(seq(obs, info)) == [SUPPLY, HOLD]


def test_the_schedule_supplies_longer_for_a_higher_target(env):
    pol = make_valve_policy("schedule", env, {"a_0": 0.1, "b_0": 1.0, "a_1": 0.1, "b_1": 1.0, "g": 0.0})
    obs, info = env.reset(seed=6)
    pol.reset(6)
    pol(obs, info)
    k = int(np.argmax(info["target_pressure_pa"]))
    assert pol.durations[0, k] == pytest.approx(pol.durations.max())
    actions = [pol(obs, info) for _ in range(80)]
    assert actions[-1].tolist() == [HOLD, HOLD]


def test_the_baselines_are_refused_off_a_valve_robot():
    env = gym.make(ROBOT, robot="robot_arm.toml")     # drives a regulator too
    with pytest.raises(ParameterError, match="3/2 valves"):
        make_policy("relay", env)
    env.close()


def test_short_batched_rollouts_are_deterministic_and_match_single_envs():
    venv = gym.make_vec(ROBOT, num_envs=2, vectorization_mode="vector_entry_point", robot=TANK_ARM,
                        episode_steps=8)
    a = rollout(venv, make_valve_policy("relay", venv), 7)
    b = rollout(venv, make_valve_policy("relay", venv), 7)
    np.testing.assert_array_equal(a["return"], b["return"])
    env = gym.make(ROBOT, robot=TANK_ARM, episode_steps=8)
    pol = make_policy("relay", env)
    obs, info = env.reset(seed=8)
    pol.reset(8)
    ret, done = 0.0, False
    while not done:
        obs, r, _, done, info = env.step(pol(obs, info))
        ret += r
    assert ret == a["return"][1]
    env.close()
    venv.close()


def test_the_privileged_mpc_leaves_the_plant_alone_and_picks_the_best_first_action():
    from pneugym.control.valves_mpc import ValveMPC

    venv = gym.make_vec(ROBOT, num_envs=1, vectorization_mode="vector_entry_point", robot=TANK_ARM)
    obs, _ = venv.reset(seed=9)
    for _ in range(3):
        obs, *_ = venv.step(np.array([[0, 0]]))
    mpc = ValveMPC(venv, horizon=1)
    mpc.reset(9)
    state = venv.get_state()
    before = venv.unwrapped._core.bladder_p.copy()
    choice = mpc(obs)[0]
    np.testing.assert_array_equal(venv.unwrapped._core.bladder_p, before)
    rewards = {}
    for a in mpc.choices:
        venv.set_state(state)
        _, r, *_ = venv.step(a[None])
        rewards[tuple(a)] = float(r[0])
    assert rewards[tuple(choice)] == max(rewards.values())
    venv.close()


def test_node_gas_is_what_the_tank_holds_and_held_nodes_are_refused():
    from pneugym.network import load_network
    from pneugym.network.batched import BatchedNetworkStepper
    from pneugym.resources import shipped

    net = load_network(shipped("model", "robot_tank_arm_network.toml"))
    st = BatchedNetworkStepper(net, batch=2)
    tank = net.components["tank"]
    want = (tank.initial_pressure_pa + net.gas.p_atm) * tank.volume_m3
    np.testing.assert_allclose(st.node_gas("tank"), want, rtol=1e-9)
    assert st.node_gas("port_shoulder").tolist() == [0.0, 0.0]       # volumeless
    with pytest.raises(ParameterError, match="no free node or tank"):
        st.node_gas("exhaust")                                        # held by the atmosphere
