"""Options of PneuGym/ArmReach-v0: per-arm domain randomisation, the "tip" and
"supply" observation sets, frame stacks and antagonistic pairs."""

import copy
import dataclasses
import hashlib
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pneugym.envs  # noqa: F401  (registers the ids)
from pneugym.chain.arm import arm_tip_poses
from pneugym.envs.arm import static_inverse_actions
from pneugym.envs.config import PneuConfig
from pneugym.envs.physics import uniform_mass
from pneugym.errors import ParameterError
from pneugym.mechanics import DEFAULT_COMPLIANCE_RAD_PER_PA

ARM = "PneuGym/ArmReach-v0"
C = DEFAULT_COMPLIANCE_RAD_PER_PA
LENGTHS = (0.10, 0.07, 0.05)
DR = {"randomize_pi_e": (0.5, 2.0), "randomize_pi_p": (0.8, 1.25),
      "randomize_viscosity": (0.5, 2.0), "randomize_compliance": (0.5, 2.0)}


def _actions(env, n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n,) + env.action_space.shape).astype(np.float32)


def _point(**factors):
    """Settings that fix domain factors (a one-point randomisation range)."""
    return {f"randomize_{k}": (v, v) for k, v in factors.items()}


# -- the default is unchanged ------------------------------------------------------------------
def _digest(settings, steps, vector=0, seed=3):
    """sha256 of the float64 observations, then rewards, of a seeded run."""
    if vector:
        env = gym.make_vec(ARM, num_envs=vector, vectorization_mode="vector_entry_point",
                           max_episode_steps=20, **settings)
    else:
        env = gym.make(ARM, **settings)
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    for a in _actions(env, steps, seed):
        obs, r, *_ = env.step(a)
        out.append(obs)
        rewards.append(r)
    env.close()
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(out, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(rewards, dtype=np.float64).tobytes())
    return h.hexdigest()


# Recorded on ae1f17b, before the options existed (x86-64, numba 0.68); bitwise, so another
# CPU or libm may round differently (see test_env_golden.py).
ARM_GOLDEN = {
    "arm": ({}, 50, 0, "734b509061354f6d1e1f08adfbc940f7bfcfb3978dce42867924c917291c81be"),
    "arm-dynamic-end": ({"mechanics": "dynamic", "observation": "end"}, 20, 0,
                        "289bac267e9ff75a6cb8dcdf9df9d65e793d67bb07ef6dfb40491c6e45f1186b"),
    "arm-vector": ({"segment_lengths_m": (0.08, 0.04)}, 50, 3,
                   "a07c212c2fea75820bce3baebd03384032e481b3b4b35dafc9fbddc8556879f9"),
}


@pytest.mark.parametrize("name", sorted(ARM_GOLDEN))
def test_default_trajectories_are_those_before_the_options(name):
    settings, steps, vector, want = ARM_GOLDEN[name]
    assert _digest(settings, steps, vector) == want


# -- Gymnasium and SB3 checkers ----------------------------------------------------------------
@pytest.mark.parametrize("settings", [
    {"observation": "tip"},
    {"observation": "supply", "frame_stack": 3, **DR},
    {"observation": "all", "frame_stack": 2, "segment_lengths_m": (0.08, 0.04)},
    {"actuation": "antagonistic", "observation": "supply", **DR},
])
def test_checkers_pass_with_the_options(settings, no_warnings):
    env = gym.make(ARM, **settings)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in no_warnings] == []


# -- observation sets and frame stacks ---------------------------------------------------------
def test_frames_are_the_none_frame_cut_or_extended_and_stacked_oldest_first():
    """"tip" = entries 0..4 (tip, target) of the "none" frame; "supply" = the "none" frame
    + each inlet's flow of the last period in fills of its segment per second (the gas
    that entered / (M_k(p_max) - M_k(0)) / dt); a stack of k holds the last k frames,
    all equal after a reset."""
    plain = gym.make(ARM, observation="none").unwrapped
    tip = gym.make(ARM, observation="tip", frame_stack=3).unwrapped
    supply = gym.make(ARM, observation="supply", frame_stack=2).unwrapped
    o_plain, _ = plain.reset(seed=2)
    o_tip, _ = tip.reset(seed=2)
    o_sup, info = supply.reset(seed=2)
    assert o_tip.shape == (15,) and o_sup.shape == (2 * 11,)
    np.testing.assert_array_equal(o_tip.reshape(3, 5), np.tile(o_plain[:5], (3, 1)))
    np.testing.assert_array_equal(o_sup.reshape(2, 11), np.tile(np.append(o_plain, [0, 0, 0]), (2, 1)))
    core = supply.core
    span = core.mass_span[0]
    np.testing.assert_allclose(span, [uniform_mass(g, core.config.gas, 1e5) - uniform_mass(g, core.config.gas, 0.0)
                                      for g in core.segment_grids], rtol=1e-12)
    history, frames, gas = [o_plain[:5]] * 3, [o_sup[11:]], info["gas_mass_pa_m3"]
    for a in _actions(plain, 8, seed=1):
        o_plain, *_ = plain.step(a)
        o_tip, *_ = tip.step(a)
        o_sup, _, _, _, info = supply.step(a)
        history.append(o_plain[:5])
        np.testing.assert_array_equal(o_tip.reshape(3, 5), np.array(history[-3:]))
        np.testing.assert_array_equal(o_sup[:11], frames[-1])  # the older frame first
        np.testing.assert_array_equal(o_sup[11:19], o_plain)
        flow = (info["gas_mass_pa_m3"] - gas) / span / 0.05
        np.testing.assert_allclose(o_sup[19:], flow, rtol=1e-5, atol=1e-6)
        frames.append(o_sup[11:])
        gas = info["gas_mass_pa_m3"]
    assert np.abs(o_sup[19:]).max() > 0.1  # the flows are not all zero
    high = supply.observation_space.high
    np.testing.assert_array_equal(high[19:22], np.float32(1.5 / 0.05))  # +-1.5 fills per period
    for e in (plain, tip, supply):
        e.close()


def test_bad_frame_settings_raise():
    with pytest.raises(ParameterError, match="frame_stack"):
        gym.make(ARM, frame_stack=0)
    with pytest.raises(ParameterError, match="observation"):
        gym.make(ARM, observation="camera")


# -- seeding and the vector env ----------------------------------------------------------------
def test_seed_gives_the_same_target_pressures_with_or_without_randomisation():
    plain, dr = gym.make(ARM), gym.make(ARM, **DR)
    factors = []
    for seed in range(12):
        _, i0 = plain.reset(seed=seed)
        _, i1 = dr.reset(seed=seed)
        np.testing.assert_array_equal(i0["target_pressure_pa"], i1["target_pressure_pa"])
        np.testing.assert_array_equal(i0["domain_factors"], np.ones(4))
        # the target: the steady tip (Eq. 19) of the target pressures under the episode's c
        s = i1["domain_factors"][3]
        p = np.repeat(i1["target_pressure_pa"][None, :, None], 10, axis=2)
        np.testing.assert_allclose(i1["target_m"], arm_tip_poses(p, s * C, LENGTHS)[0, :2], rtol=1e-12)
        factors.append(i1["domain_factors"])
    factors = np.array(factors)
    for k, (lo, hi) in enumerate(DR.values()):
        assert np.all((factors[:, k] >= lo) & (factors[:, k] <= hi))
        assert np.ptp(np.log(factors[:, k])) > 0.3 * np.log(hi / lo)  # they do vary
    plain.close()
    dr.close()


def test_seeded_randomised_runs_are_deterministic():
    def run(seed):
        env = gym.make(ARM, observation="supply", frame_stack=2, **DR)
        obs, info = env.reset(seed=seed)
        out, rewards = [obs], []
        for a in _actions(env, 20, seed=4):
            obs, r, *_ = env.step(a)
            out.append(obs)
            rewards.append(r)
        env.close()
        return np.array(out), np.array(rewards), info["domain_factors"]

    a, b, c = run(5), run(5), run(6)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[2], c[2])


@pytest.mark.parametrize("settings", [{"observation": "supply", "frame_stack": 3, **DR},
                                      {"actuation": "antagonistic", "observation": "tip",
                                       "frame_stack": 2, "segment_lengths_m": (0.08, 0.04), **DR}])
def test_vector_env_equals_single_envs_with_randomisation_and_frames(settings):
    b, steps = 3, 25  # 10-step episodes: autoresets (new domain draws) included
    vec = gym.make_vec(ARM, num_envs=b, vectorization_mode="vector_entry_point",
                       max_episode_steps=10, **settings)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(ARM, max_episode_steps=10, **settings)
                                     for _ in range(b)])
    o1, i1 = vec.reset(seed=4)
    o2, i2 = sync.reset(seed=4)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(i1["domain_factors"], i2["domain_factors"])
    rng = np.random.default_rng(2)
    for _ in range(steps):
        a = rng.uniform(-1, 1, vec.action_space.shape).astype(np.float32)
        o1, r1, _, t1, i1 = vec.step(a)
        o2, r2, _, t2, i2 = sync.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(t1, t2)
        np.testing.assert_array_equal(i1["domain_factors"], i2["domain_factors"])
    vec.close()
    sync.close()


# -- the factors change the physics as they should ---------------------------------------------
def _hold(settings, steps, seed=0, action=None):
    """(bladder pressures (steps+1, S, N), infos) holding one action from reset."""
    env = gym.make(ARM, **settings)
    _, info = env.reset(seed=seed)
    a = np.ones(env.action_space.shape, np.float32) if action is None else action
    p, infos = [info["bladder_pressure_pa"]], [info]
    for _ in range(steps):
        *_, info = env.step(a)
        p.append(info["bladder_pressure_pa"])
        infos.append(info)
    env.close()
    return np.array(p), infos


def test_viscosity_factor_stretches_time():
    """The flow law carries mu only as a time scale (Eq. 11: flux = -(k/mu) dp/dx), so with
    mu x 2 every bladder at 2t reads what it read at t: p_2mu(2 t) = p_mu(t), in every
    segment of the arm."""
    p1, _ = _hold({}, 20)
    p2, i2 = _hold(_point(viscosity=2.0), 40)
    assert i2[0]["domain_factors"][2] == pytest.approx(2.0, rel=1e-12)
    np.testing.assert_allclose(p2[::2], p1, atol=1e-3 * 1e5)  # measured 1.0e-4 p_max
    assert np.all(p2[10, :, -1] < p1[10, :, -1] - 0.02e5)  # the far ends fill later


def test_compliance_factor_doubles_the_bend():
    """Eq. 19: joint angle = c p, and c does not enter the gas: with c x 2 the pressures are
    the same and every heading doubles; the target is the steady tip under 2c, and holding
    the target pressures still reaches it."""
    seed = 1
    _, i1 = _hold({}, 0, seed)
    action = static_inverse_actions(i1[0]["target_pressure_pa"], 1e5)
    p1, i1 = _hold({}, 120, seed, action)
    p2, i2 = _hold(_point(compliance=2.0), 120, seed, action)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_allclose([i["tip_heading_rad"] for i in i2],
                               [2 * i["tip_heading_rad"] for i in i1], rtol=1e-12, atol=1e-15)
    # the residual bend doubles with c too, so the residual distance is about twice
    assert i1[-1]["distance"] < 0.01 and i2[-1]["distance"] < 0.02
    assert np.hypot(*(i2[-1]["target_m"] - i1[-1]["target_m"])) > 0.05 * sum(LENGTHS)


def test_dynamic_mode_uses_the_episodes_compliance():
    """The MuJoCo arm's position actuators track c p with the episode's c."""
    _, infos = _hold({"mechanics": "dynamic", **_point(compliance=2.0)}, 30,
                     action=np.full(3, 0.2, np.float32))
    info = infos[-1]
    want = arm_tip_poses(info["bladder_pressure_pa"][None], 2.0 * C, LENGTHS)[0]
    nominal = arm_tip_poses(info["bladder_pressure_pa"][None], C, LENGTHS)[0]
    # (the pressures still rise at 1.5 s, so the inertial arm trails its targets a little)
    assert np.hypot(*(info["tip_m"] - want[:2])) < 5e-3 * sum(LENGTHS)
    assert np.hypot(*(nominal[:2] - want[:2])) > 0.1 * sum(LENGTHS)


def test_pi_p_and_pi_e_factors_set_the_gas_and_the_reward_normaliser():
    """Gas content (p + p_atm) V: with p_atm x 2 the resting gas doubles (the resting volume
    does not depend on p_atm); a wall with E x 0.5 swells more (thin shell, Eq. 12), so one
    fill M(p_max) - M(0) is larger, it fills later, and the reward's gas term divides by the
    episode's fills: reward_gas = -0.1 sum_k drawn_k / sum_k fill_k."""
    cfg = PneuConfig()
    base = [dataclasses.replace(cfg.actuator, length=L).grid(model="resolved", cells_per_channel=2)
            for L in LENGTHS]
    rest = [uniform_mass(g, cfg.gas, 0.0) for g in base]
    _, ip = _hold(_point(pi_p=2.0), 1)
    np.testing.assert_allclose(ip[0]["gas_mass_pa_m3"], 2.0 * np.array(rest), rtol=1e-9)
    soft = [dataclasses.replace(cfg.actuator, length=L, youngs=0.5 * cfg.actuator.youngs)
            .grid(model="resolved", cells_per_channel=2) for L in LENGTHS]
    fill = sum(uniform_mass(g, cfg.gas, 1e5) - uniform_mass(g, cfg.gas, 0.0) for g in soft)
    fill0 = sum(uniform_mass(g, cfg.gas, 1e5) - uniform_mass(g, cfg.gas, 0.0) for g in base)
    assert fill > 1.05 * fill0
    pe, ie = _hold(_point(pi_e=0.5), 10)
    p0, _ = _hold({}, 10)
    assert np.all(pe[10, :, -1] < p0[10, :, -1])
    drawn = ie[1]["gas_mass_pa_m3"] - ie[0]["gas_mass_pa_m3"]
    assert ie[1]["reward_gas"] == pytest.approx(-0.1 * drawn.sum() / fill, rel=1e-6)


# -- state -------------------------------------------------------------------------------------
@pytest.mark.parametrize("settings", [{"observation": "supply", "frame_stack": 4, **DR},
                                      {"actuation": "antagonistic", "mechanics": "dynamic", **DR}])
def test_state_round_trip_keeps_the_domain_and_the_stack(settings):
    env = gym.make(ARM, **settings).unwrapped
    env.reset(seed=1)
    for a in _actions(env, 4):
        env.step(a)
    state = env.get_state()
    twin = copy.deepcopy(env)
    after = [env.step(a)[0] for a in _actions(env, 6, seed=5)]
    reset_after = env.reset()[1]["domain_factors"]
    env.set_state(state)
    again = [env.step(a)[0] for a in _actions(env, 6, seed=5)]
    np.testing.assert_array_equal(np.array(after), np.array(again))
    np.testing.assert_array_equal(env.reset()[1]["domain_factors"], reset_after)  # rng restored
    copied = [twin.step(a)[0] for a in _actions(env, 6, seed=5)]
    np.testing.assert_array_equal(np.array(after), np.array(copied))
    restored = pickle.loads(pickle.dumps(twin))
    assert restored.core.actuation == env.core.actuation
    env.close()
    twin.close()


def test_vector_state_round_trip_with_options():
    vec = gym.make_vec(ARM, num_envs=2, vectorization_mode="vector_entry_point",
                       max_episode_steps=5, observation="tip", frame_stack=2, **DR)
    vec.reset(seed=3)
    acts = np.random.default_rng(1).uniform(-1, 1, (10, 2, 3)).astype(np.float32)
    for a in acts[:3]:
        vec.step(a)
    state = vec.get_state()
    after = [vec.step(a)[0] for a in acts[3:]]
    vec.set_state(state)
    again = [vec.step(a)[0] for a in acts[3:]]
    np.testing.assert_array_equal(np.array(after), np.array(again))
    other = gym.make_vec(ARM, num_envs=2, vectorization_mode="vector_entry_point", observation="tip")
    other.reset(seed=0)
    with pytest.raises(ParameterError, match="does not fit"):
        other.set_state(state)
    vec.close()
    other.close()


# -- antagonistic pairs ------------------------------------------------------------------------
def test_antagonistic_pair_bends_by_the_pressure_difference():
    """Joint angle c (p_a - p_b) per bladder pair: equal sides leave the arm straight, side b
    alone mirrors side a alone (y -> -y), and every 2 S channel is in one batched stepper."""
    env = gym.make(ARM, actuation="antagonistic", segment_lengths_m=(0.08, 0.04)).unwrapped
    assert env.action_space.shape == (4,)
    assert env.observation_space.shape == (5 + 4 + 4 * 10,)

    def hold(action, n=20):
        env.reset(seed=0)
        for _ in range(n):
            obs, _, _, _, info = env.step(np.array(action, np.float32))
        return obs, info

    _, both = hold([0.5, 0.5, 0.5, 0.5])
    assert env.core.stepper.p.shape[0] == 4  # one stepper, 2 S channels
    assert abs(both["tip_heading_rad"]) < 1e-12 and abs(both["tip_m"][1]) < 1e-12
    np.testing.assert_allclose(both["tip_m"][0], 0.12, rtol=1e-12)
    obs_a, side_a = hold([1.0, -1.0, 1.0, -1.0])
    _, side_b = hold([-1.0, 1.0, -1.0, 1.0])
    assert side_a["tip_m"][1] > 0.02
    np.testing.assert_allclose(side_b["tip_m"], side_a["tip_m"] * [1, -1], rtol=1e-12, atol=1e-15)
    p = side_a["bladder_pressure_pa"]  # (2 S, N): segment 0 side a, side b, segment 1 ...
    net = (p[0::2] - p[1::2])[None]
    np.testing.assert_allclose(side_a["tip_heading_rad"], arm_tip_poses(net, C, (0.08, 0.04))[0, 2],
                               rtol=1e-12)
    np.testing.assert_allclose(obs_a[5:9], side_a["inlet_pressure_pa"] / 1e5, rtol=1e-6)
    env.close()


def test_antagonistic_targets_span_both_sides_and_the_static_inverse_reaches_them():
    env = gym.make(ARM, actuation="antagonistic", segment_lengths_m=(0.06, 0.04))
    signs = []
    for seed in range(6):
        _, info = env.reset(seed=seed)
        u = info["target_pressure_pa"] / 1e5
        assert np.all((np.abs(u) >= 0.1) & (np.abs(u) <= 0.9))
        signs.extend(np.sign(u))
        action = static_inverse_actions(info["target_pressure_pa"], 1e5, sides=2)
        for _ in range(120):
            *_, info = env.step(action)
        assert info["distance"] < 0.01
    assert -1 in signs and 1 in signs
    env.close()


def test_baselines_drive_a_pair_by_its_net_pressure():
    """The PID's bend of a pair is its net mean pressure (Eq. 19 of p_a - p_b); its set
    point u in [-1, 1] goes to side a if positive, side b if negative (the other vented);
    the MPC plans with a pair too."""
    from pneugym.control.arm import ArmMPC, ArmPID, segment_actions

    env = gym.make(ARM, actuation="antagonistic", segment_lengths_m=(0.06, 0.04))
    obs, info = env.reset(seed=2)
    obs, _, _, _, info = env.step(np.array([0.2, -0.6, -1.0, 0.4], np.float32))
    p = info["bladder_pressure_pa"]
    u_star = info["target_pressure_pa"] / 1e5
    want = np.clip(u_star + 3.0 * (u_star - (p[0::2] - p[1::2]).mean(axis=1) / 1e5), -1.0, 1.0)
    pid = ArmPID(env, (3.0, 0.0, 0.0))
    np.testing.assert_allclose(pid.command(info), want, rtol=1e-12)
    np.testing.assert_array_equal(segment_actions([0.5, -0.25], 2), [0.0, -1.0, -1.0, -0.5])
    mpc = ArmMPC(env, horizon=2, grid=3)
    assert mpc(obs, info).shape == (4,)
    mpc.close()
    env.close()


def test_scene_compliance_can_change_and_is_checked():
    """ArmScene.set_compliance: the next pose is Eq. 19 with the new c; c <= 0, an unknown
    channel or a wrong count raise ParameterError naming compliance_rad_per_pa."""
    from pneugym.chain.arm import ArmScene

    scene = ArmScene((0.1, 0.05), 4)
    p = np.full((2, 4), 4e4)
    scene.set_compliance([2 * C, 0.5 * C])
    scene.set_pose(p)
    want = arm_tip_poses(p[None], [2 * C, 0.5 * C], (0.1, 0.05))[0]
    np.testing.assert_allclose(scene.tip_pose(), want, atol=1e-12)
    for bad in (-C, 0.0, [C, C, C]):
        with pytest.raises(ParameterError, match="compliance_rad_per_pa"):
            scene.set_compliance(bad)
    with pytest.raises(ParameterError, match="compliance_rad_per_pa"):
        scene.coupling.set_compliance({7: C})
    with pytest.raises(ParameterError, match="compliance_rad_per_pa"):
        arm_tip_poses(p[None], [C, C, C], (0.1, 0.05))
