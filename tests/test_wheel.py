"""The wheel works outside the clone: a user who installs pneugym from a built wheel (not
editable) can render every env id, run dynamic mechanics, simulate a shipped network and roll
out a shipped agent, with every file the package needs inside the wheel.

The work is tests/_wheel_job.py, started in the background when these tests are collected
(tests/conftest.py); each test reads one part of its report."""

import json
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def report(request):
    from _wheel_job import session_report

    return session_report(request.config)


def _ok(part: dict, what: str) -> str:
    assert part["rc"] == 0, f"{what}: rc {part['rc']}\n{part['stdout']}\n{part['stderr']}"
    return part["stdout"]


def test_the_wheel_holds_what_the_package_needs_and_no_clone_folders(report):
    _ok(report["build"], "pip wheel")
    assert report["missing"] == [] and report["stray"] == []
    _ok(report["install"], "pip install of the wheel")


def test_an_installed_wheel_renders_every_id_and_runs_dynamic_mechanics(report):
    frames = json.loads(_ok(report["envs"], "envs").strip().splitlines()[-1])
    assert len(frames) >= 5


def test_an_installed_wheel_simulates_a_shipped_network_and_rolls_out_a_shipped_agent(report):
    user = Path(report["user_dir"])
    _ok(report["network"], "simulate --network models/network_manifold.toml")
    assert json.loads((user / "net.json").read_text())["kind"]
    assert "PneuGym/BendReach-v0" in _ok(report["rollout"], "rollout --policy bendreach_ppo")
    assert (user / "v.mp4").stat().st_size > 0 and (user / "v.png").stat().st_size > 0
    _ok(report["config"], "simulate --config fig4_actuator.toml")
