"""The fluid kernel's threads: serial by default, parallel on request, same numbers (19.1)."""

import gymnasium as gym
import numpy as np
import pytest

from pneugym.bench import _timing as tm
from pneugym.envs import PneuConfig
from pneugym.errors import ParameterError
from pneugym.fluid import BladderActuator, FluidStepper


def _rollout(fluid_parallel: bool, env_id: str, steps: int = 12):
    envs = gym.make_vec(env_id, num_envs=6, vectorization_mode="vector_entry_point",
                        fluid_parallel=fluid_parallel)
    obs, _ = envs.reset(seed=3)
    envs.action_space.seed(3)
    out = [obs]
    for _ in range(steps):
        obs, reward, _, _, info = envs.step(envs.action_space.sample())
        out += [obs, reward, info["bladder_pressure_pa"]]
    assert envs.unwrapped.core.stepper.parallel is fluid_parallel
    envs.close()
    return out


def test_serial_is_the_default_everywhere():
    """A threaded loop that stalls on a shared machine must be asked for, not assumed."""
    assert PneuConfig().fluid_parallel is False
    st = FluidStepper([BladderActuator().grid()] * 8)
    assert st.parallel is False
    assert FluidStepper([BladderActuator().grid()] * 8, parallel=True).parallel is True


@pytest.mark.parametrize("env_id", ["PneuGym/BendReach-v0", "PneuGym/ValveReach-v0"])
def test_parallel_and_serial_give_the_same_numbers_bit_for_bit(env_id):
    """Channels are independent: the thread layout must not change a single bit."""
    for a, b in zip(_rollout(False, env_id), _rollout(True, env_id)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("bad", ["yes", 1, None, 0.0])
def test_fluid_parallel_must_be_a_bool(bad):
    with pytest.raises(ParameterError, match="fluid_parallel"):
        PneuConfig(fluid_parallel=bad)
    with pytest.raises(ParameterError, match="parallel"):
        FluidStepper(BladderActuator().grid(), parallel=bad)


def test_busy_cores_are_always_killed():
    """The benchmark's background spinners die with the block, also when it raises."""
    with pytest.raises(RuntimeError, match="inside"):
        with tm.busy_cores(1) as procs:
            assert len(procs) == 1 and procs[0].is_alive()
            raise RuntimeError("inside")
    assert not procs[0].is_alive()


def test_the_threads_benchmark_measures_both_kernels_under_load_and_cleans_up():
    """``pneugym bench env``'s threads table: one row per busy-process count, both kernels."""
    import multiprocessing

    from pneugym.bench.env import measure_threads, threads_markdown

    th = measure_threads(vector_steps=2, repeats=1, num_envs=2, busy=(0, 1))
    assert [r["busy_processes"] for r in th["rows"]] == [0, 1]
    for r in th["rows"]:
        assert r["serial_env_steps_per_s"] > 0 and r["parallel_env_steps_per_s"] > 0
        assert r["parallel_over_serial"] == pytest.approx(
            r["parallel_env_steps_per_s"] / r["serial_env_steps_per_s"])
    assert not multiprocessing.active_children()
    table = "\n".join(threads_markdown(th))
    assert "| busy processes | serial env-steps/s | parallel env-steps/s |" in table
    assert table.count("\n| ") >= 3
