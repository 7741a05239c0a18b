"""Saved models are loaded as data: nothing in a model file (or beside it) runs as code, the
model runs on the env it was trained on, and its algorithm is recorded or read, not guessed."""

import base64
import json
import os
import pickle
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import pneugym.envs  # noqa: F401
from pneugym.cli import main as cli_main
from pneugym.errors import ParameterError

sb3 = pytest.importorskip("pneugym.sb3")
load_model_policy, make_policy, policy_env = sb3.load_model_policy, sb3.make_policy, sb3.policy_env

BEND, VALVE = "PneuGym/BendReach-v0", "PneuGym/ValveReach-v0"
MODELS = Path(__file__).resolve().parents[2] / "train" / "models"


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


class Payload:
    """Unpickling this creates the directory ``marker``: the proof that a file ran code."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.mkdir, (self.marker,)


def _serialized(marker) -> dict:
    return {":type:": "<class 'numpy.ndarray'>",
            ":serialized:": base64.b64encode(pickle.dumps(Payload(marker))).decode()}


def _tiny_model(tmp_path, algo="ppo", env_id=BEND, record=True) -> Path:
    venv = sb3.make_sb3_vec_env(env_id, 1, seed=0, max_episode_steps=4, fluid_model="longwave")
    cls = sb3.check_algorithm(algo, venv.action_space)
    kwargs = {"ppo": {"n_steps": 4, "batch_size": 4}, "a2c": {"n_steps": 4}}.get(algo, {})
    model = cls("MlpPolicy", venv, seed=0, device="cpu", policy_kwargs={"net_arch": [4]}, **kwargs)
    path = tmp_path / f"{algo}.zip"
    model.save(path)
    venv.close()
    if record:
        sb3.write_model_record(path, sb3.ModelRecord(env_id=env_id, env_kwargs={"fluid_model": "longwave"},
                                                     algo=algo))
    return path


def _rewrite_zip(path, out, data_changes=None, replace=None) -> Path:
    """A copy of the zip ``path`` with entries of its data JSON (or whole members) replaced."""
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w") as dst:
        for name in src.namelist():
            content = src.read(name)
            if name == "data" and data_changes:
                content = json.dumps({**json.loads(content), **data_changes}).encode()
            if replace and name in replace:
                content = replace[name]
            dst.writestr(name, content)
    record = sb3.record_path(path)
    if record.is_file():
        sb3.record_path(out).write_text(record.read_text())
    return out


def _env(env_id=BEND, **kwargs):
    return gym.make(env_id, fluid_model="longwave", max_episode_steps=4, **kwargs)


def test_sb3s_own_loader_runs_a_pickled_data_entry(tmp_path):
    """The threat the loader below must stop (if SB3 ever stops unpickling, this tells)."""
    from stable_baselines3 import PPO

    marker = tmp_path / "ran"
    evil = _rewrite_zip(_tiny_model(tmp_path), tmp_path / "evil.zip", {"_last_obs": _serialized(marker)})
    PPO.load(evil, device="cpu")
    assert marker.exists()


@pytest.mark.parametrize("algo, env_id", [("ppo", BEND), ("a2c", BEND), ("sac", BEND), ("td3", BEND),
                                          ("dqn", VALVE)])
def test_a_model_whose_pickled_entries_carry_code_loads_without_running_it(tmp_path, algo, env_id):
    good = _tiny_model(tmp_path, algo, env_id)
    with zipfile.ZipFile(good) as archive:
        data = json.loads(archive.read("data"))
    pickled = [k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v]
    assert {"policy_class", "observation_space", "action_space", "lr_schedule"} <= set(pickled)
    marker = tmp_path / "ran"
    # the readable fields stay (they describe the spaces); every pickle becomes the payload
    evil = _rewrite_zip(good, tmp_path / "evil.zip",
                        {k: {**data[k], ":serialized:": _serialized(marker)[":serialized:"]} for k in pickled})
    env = _env(env_id)
    obs, info = env.reset(seed=3)
    action = load_model_policy(evil, env=env)(obs, info)
    assert not marker.exists()
    np.testing.assert_array_equal(action, load_model_policy(good, env=env)(obs, info))
    env.close()


def test_a_pickled_entry_that_cannot_be_rebuilt_is_refused_unread(tmp_path):
    marker = tmp_path / "ran"
    evil = _rewrite_zip(_tiny_model(tmp_path), tmp_path / "evil.zip", {"surprise": _serialized(marker)})
    with pytest.raises(ParameterError, match="'surprise' is a pickled object"):
        load_model_policy(evil)
    assert not marker.exists()


def test_torch_weights_are_read_weights_only(tmp_path):
    import io

    marker = tmp_path / "ran"
    buffer = io.BytesIO()
    torch.save({"mlp_extractor.weight": Payload(marker)}, buffer)
    evil = _rewrite_zip(_tiny_model(tmp_path), tmp_path / "evil.zip", replace={"policy.pth": buffer.getvalue()})
    with pytest.raises(ParameterError, match="could not load"):
        load_model_policy(evil)
    assert not marker.exists()


def test_a_pickle_beside_a_model_is_refused_unread(tmp_path):
    model = _tiny_model(tmp_path)
    marker = tmp_path / "ran"
    sb3.pickle_path(model).write_bytes(pickle.dumps(Payload(marker)))
    with pytest.raises(ParameterError, match=r"ppo.vecnormalize.pkl: pickled normalisation statistics are refused"):
        load_model_policy(model)
    assert not marker.exists()
    assert cli_main(["rollout", "--policy", str(model), "--steps", "2"]) == 2
    assert not marker.exists()


def test_a_garbage_zip_is_a_one_line_error(tmp_path):
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ParameterError, match="is not a stable-baselines3 model zip"):
        load_model_policy(bad, env=_env())


@pytest.mark.parametrize("algo, env_id", [("a2c", BEND), ("sac", BEND), ("td3", BEND), ("ddpg", BEND),
                                          ("dqn", VALVE), ("ppo", VALVE)])
def test_every_algorithm_loads_from_its_record_or_from_the_zip_alone(tmp_path, algo, env_id):
    cls = sb3.ALGORITHMS[algo][0]
    recorded = load_model_policy(_tiny_model(tmp_path, algo, env_id)).model
    assert type(recorded) is cls
    (tmp_path / "old").mkdir()
    old = _tiny_model(tmp_path / "old", algo, env_id, record=False)
    env = _env(env_id)
    detected = load_model_policy(old, env=env).model  # no .env.json: read from the zip's JSON
    assert isinstance(detected, cls) or (algo == "ddpg" and type(detected).__name__ in ("DDPG", "TD3"))
    env.close()


def test_a_recorded_algorithm_that_contradicts_the_zip_is_refused(tmp_path):
    model = _tiny_model(tmp_path, "sac")
    with pytest.raises(ParameterError, match="algo=ppo, but .* records sac"):
        load_model_policy(model, algo="ppo")
    sb3.write_model_record(model, sb3.ModelRecord(env_id=BEND, env_kwargs={}, algo="ppo"))
    with pytest.raises(ParameterError, match="could not load .* as ppo: it holds a sac model"):
        load_model_policy(model)


def test_a_model_is_refused_on_a_task_it_was_not_trained_on():
    with pytest.raises(ParameterError, match="trained on PneuGym/ValveReach-v0 .*refusing to run it on "
                                             "PneuGym/BendReach-v0"):
        make_policy(str(MODELS / "valvereach_ppo.zip"), gym.make(BEND))
    with pytest.raises(ParameterError, match="env 'PneuGym/ValveReach-v0' is not the env "
                                             "'PneuGym/BendReach-v0'"):
        policy_env(str(MODELS / "bendreach_ppo.zip"), VALVE)
    assert policy_env(str(MODELS / "valvereach_ppo.zip")) == (VALVE, {})
    assert policy_env(str(MODELS / "valvereach_ppo.zip"), settings={"fluid_model": "longwave"}) == (
        VALVE, {"fluid_model": "longwave"})


def test_a_model_is_refused_on_spaces_it_was_not_trained_with():
    env = gym.make(BEND, observation="end")
    with pytest.raises(ParameterError, match=r"observation space Box shape \(16,\) float32; .* has Box shape "
                                             r"\(7,\) float32"):
        make_policy(str(MODELS / "bendreach_ppo.zip"), env)
    env.close()


@pytest.mark.parametrize("argv, match", [
    (["--env", VALVE, "--policy", str(MODELS / "bendreach_ppo.zip")], "is not the env"),
    (["--policy", ""], "policy must be one of"),
    (["--policy", "missing.zip"], "'missing.zip' is none of these"),
    (["--seed", "-1"], "--seed must be an integer >= 0"),
    (["--env", "CartPole-v1"], "--env must be one of PneuGym/BendReach-v0"),
])
def test_rollout_bad_input_is_one_line_naming_the_parameter(capsys, argv, match):
    assert cli_main(["rollout", *argv, "--steps", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err


@pytest.mark.parametrize("record, match", [
    ({"env_id": "os:Anything-v0", "env_kwargs": {}}, "env_id must be one of PneuGym/BendReach-v0"),
    ({"env_id": BEND, "env_kwargs": {}, "algo": "trpo"}, "algo must be one of"),
    ({"env_id": BEND, "env_kwargs": [], "algo": "ppo"}, "env_kwargs must be a dict"),
    ({"env_id": BEND, "code": "x"}, "a model record is a JSON object"),
])
def test_a_bad_model_record_is_refused_naming_the_field(tmp_path, record, match):
    model = _tiny_model(tmp_path)
    sb3.record_path(model).write_text(json.dumps(record))
    with pytest.raises(ParameterError, match=match):
        load_model_policy(model)


@pytest.mark.parametrize("path", sorted(MODELS.glob("*.zip")), ids=lambda p: p.stem)
def test_every_shipped_model_loads_on_its_recorded_env_and_acts(path):
    """Each model in train/models runs on the env id and settings of its record (for the
    residual arm agent: one residual per segment) and gives actions of that env's space."""
    env_id, kwargs = policy_env(str(path))
    env = gym.make(env_id, **kwargs)
    policy = make_policy(str(path), env)
    obs, info = env.reset(seed=0)
    policy.reset(0)
    for _ in range(3):
        action = policy(obs, info)
        assert env.action_space.contains(np.asarray(action, dtype=env.action_space.dtype))
        obs, _, _, _, info = env.step(action)
    env.close()


def test_a_zip_bomb_is_refused_before_it_is_inflated(tmp_path):
    """A model zip whose data entry inflates past MAX_DATA_BYTES (16 MiB of zeros, 16 kB on
    disk) is refused from its declared size, unread."""
    model, bomb = _tiny_model(tmp_path), tmp_path / "bomb.zip"
    with zipfile.ZipFile(model) as src, zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as dst:
        for name in src.namelist():
            dst.writestr(name, b"\0" * (sb3.MAX_DATA_BYTES + 1) if name == "data" else src.read(name))
    sb3.record_path(bomb).write_text(sb3.record_path(model).read_text())
    assert bomb.stat().st_size < 10**6
    with pytest.raises(ParameterError, match="zip entry 'data' inflates to 16,777,217 bytes; at most"):
        load_model_policy(bomb, env=_env())


def test_every_zip_entry_is_capped_declared_and_read(tmp_path, monkeypatch):
    """Each entry's declared size is capped, and an entry that inflates past what it declares
    (a forged size) is refused."""
    model = _tiny_model(tmp_path)
    monkeypatch.setattr(sb3, "MAX_ENTRY_BYTES", 100)
    with pytest.raises(ParameterError, match="zip entry '.*' inflates to .* bytes; at most 100$"):
        load_model_policy(model, env=_env())
    monkeypatch.undo()
    raw = bytearray(model.read_bytes())
    with zipfile.ZipFile(model) as archive:
        info = archive.getinfo("policy.pth")
    central = raw.find(b"PK\x01\x02")
    while raw[central + 46:central + 46 + len(info.filename)] != info.filename.encode():
        central = raw.find(b"PK\x01\x02", central + 4)
    raw[central + 24:central + 28] = (10).to_bytes(4, "little")   # declare 10 bytes
    forged = tmp_path / "forged.zip"
    forged.write_bytes(bytes(raw))
    sb3.record_path(forged).write_text(sb3.record_path(model).read_text())
    with pytest.raises(ParameterError, match="not a stable-baselines3 model zip|inflates past"):
        load_model_policy(forged, env=_env())


@pytest.mark.parametrize("key, words", [("predict", "would replace PPO.predict"),
                                        ("_setup_model", "would replace PPO._setup_model"),
                                        ("learn", "would replace"), ("__class__", "is not an attribute name"),
                                        ("extra_field", "unknown data entry 'extra_field'")])
def test_a_data_entry_that_would_replace_a_method_or_is_unknown_is_refused(tmp_path, key, words):
    """SB3 sets every data entry on the model: ``"predict": 1`` replaced the method (and
    the rollout died with "'int' object is not callable"); an entry no model has is refused."""
    model = _tiny_model(tmp_path)
    bad = _rewrite_zip(model, tmp_path / "bad.zip", data_changes={key: 1})
    with pytest.raises(ParameterError, match=f"data entry '{key}'|{words}") as err:
        load_model_policy(bad, env=_env())
    assert words in str(err.value)


def test_a_deeply_nested_record_is_a_one_line_error(tmp_path):
    model = _tiny_model(tmp_path)
    sb3.record_path(model).write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ParameterError, match="not a JSON model record \\(nested too deeply\\)"):
        load_model_policy(model, env=_env())


def test_a_bad_linear_schedule_names_the_record_and_field(tmp_path):
    model = _tiny_model(tmp_path)
    record = json.loads(sb3.record_path(model).read_text())
    record["algo_kwargs"] = {"clip_range": "linear:abc"}
    sb3.record_path(model).write_text(json.dumps(record))
    with pytest.raises(ParameterError, match=r"ppo.env.json: algo_kwargs.clip_range = 'linear:abc'"):
        load_model_policy(model, env=_env())
