"""train/evaluate.py refuses a model's hostile record with one line, as rollout does."""

import json
import shutil
import sys
from pathlib import Path

import pytest

TRAIN_DIR = Path(__file__).resolve().parents[2] / "train"
if str(TRAIN_DIR) not in sys.path:  # train/ is scripts, not a package
    sys.path.insert(0, str(TRAIN_DIR))
MODEL = TRAIN_DIR / "models" / "bendreach_ppo.zip"


def _copy(tmp_path, change) -> Path:
    out = tmp_path / MODEL.name
    shutil.copy(MODEL, out)
    record = json.loads(MODEL.with_suffix(".env.json").read_text())
    change(record)
    out.with_suffix(".env.json").write_text(json.dumps(record) if isinstance(record, dict) else record)
    return out


@pytest.mark.parametrize("change, match", [
    (lambda r: r["env_kwargs"].update(render_mode="human"), "render_mode='human' needs a display"),
    (lambda r: r["algo_kwargs"].update(clip_range="linear:abc"), "algo_kwargs.clip_range = 'linear:abc'"),
])
def test_evaluate_refuses_a_hostile_record_with_one_line(tmp_path, capsys, monkeypatch, change, match):
    """render_mode human in .env.json (no display) died with a DisplayError traceback; a
    bad schedule with "could not convert string to float" naming neither file nor field."""
    from evaluate import main

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    model = _copy(tmp_path, change)
    assert main(["--policy", str(model), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err


def test_evaluate_refuses_a_deeply_nested_record_with_one_line(tmp_path, capsys):
    from evaluate import main

    model = _copy(tmp_path, lambda r: None)
    model.with_suffix(".env.json").write_text("{\"env_id\": " + "[" * 100_000)
    assert main(["--policy", str(model), "--episodes", "1"]) == 2
    assert "nested too deeply" in capsys.readouterr().err


@pytest.mark.parametrize("argv, match", [
    (["--policy", "pid", "--model-set", "regulator_lag_s=0"], "--model-set is for --policy mpc_estimated"),
    (["--policy", "mpc_estimated", "--model-set", "actuator.n_bladders=6"], "[env] fields only"),
])
def test_model_set_is_refused_with_one_line_where_it_means_nothing(capsys, argv, match):
    from evaluate import main

    assert main([*argv, "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err
