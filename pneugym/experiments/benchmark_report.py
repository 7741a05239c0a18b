"""The results tables of docs/benchmark.md, written from the saved per-episode records.

``pneugym baselines report`` reads the JSON files of ``train/evaluate.py`` (one record per
test episode and policy, ``train/results/``) and writes each table of :data:`TABLES` between
its markers in the page (``<!-- report: NAME -->`` ... ``<!-- /report: NAME -->``), so every
number of those tables is written by the code that computes it; ``--check`` only compares.

Per row (a task, possibly in a shifted setting): the **best agent** (highest mean return of
the row's agents), the **best non-privileged baseline** (highest mean of the baselines that
read only what the agent reads), the paired difference agent - baseline per episode (mean
and 95 % half-width 1.96 s / sqrt(n), median, episodes the agent wins) with the verdict of
:func:`verdict`, and the **privileged MPC** where the row has one (it reads the plant's
state: a headroom reference), with its compute per step and its paired margin over the
baseline. Rows need the same seeds for every policy (refused otherwise).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pneugym.errors import ParameterError

#: Display names of the policies' labels (a row's ``names`` overrides single ones).
NAMES = {
    "track_ppo": "PPO", "track_sac": "SAC", "bend_uncertain_ppo": "PPO, 8 frames",
    "bend_uncertain_sac": "SAC", "bend_uncertain_ppo_nohistory": "PPO, no history",
    "bendreach_ppo": "PPO", "bendreach_sac": "SAC", "bendreach_ppo_lrdecay": "PPO, lr decay",
    "valvereach_ppo": "PPO", "arm_ppo": "PPO", "arm_residual_ppo": "residual PPO on `pid_ik` (Kp 6)",
    "arm_residual_sac": "residual SAC on `pid_ik` (Kp 6)", "identify": "identify-then-act (re-tuned)",
    "static": "static inverse", "bangbang": "bang-bang", "pid_ik": "`pid_ik` (re-tuned)",
    "mpc_estimated": "MPC on estimated state", "mpc": "MPC",
}


@dataclass(frozen=True)
class Row:
    """One row: ``files`` (under the results folder) hold every policy named."""

    task: str
    files: tuple
    agents: tuple
    baselines: tuple
    privileged: str | None = None
    setting: str = "registered"
    names: dict = field(default_factory=dict)

    def name(self, label: str) -> str:
        return self.names.get(label, NAMES.get(label, label))


#: The rows of each table of docs/benchmark.md.
TABLES = {
    "main": (
        Row("`Track-v0`", ("track_eval.json", "track_mpc.json", "track_mpc_estimated.json"),
            ("track_ppo", "track_sac"), ("pid", "static", "mpc_estimated"), "mpc",
            names={"pid": "PID, filtered D + lead (re-tuned)"}),
        Row("`BendReachUncertain-v0`", ("bend_uncertain_eval.json", "bend_uncertain_mpc.json",
                                        "bend_uncertain_mpc_estimated.json"),
            ("bend_uncertain_ppo", "bend_uncertain_sac", "bend_uncertain_ppo_nohistory"),
            ("identify", "pid", "static", "mpc_estimated"), "mpc",
            names={"pid": "PID, nominal-c feed-forward (re-tuned)"}),
        Row("`BendReach-v0`", ("bench_bendreach.json",),
            ("bendreach_ppo", "bendreach_sac", "bendreach_ppo_lrdecay"), ("pid", "bangbang"),
            names={"pid": "PID (re-tuned)"}),
        Row("`ValveReach-v0`", ("bench_valvereach.json",), ("valvereach_ppo",), ("pid", "bangbang"),
            names={"pid": "PID relay (re-tuned)"}),
        Row("`ArmReach-v0`", ("bench_arm.json", "arm_mpc.json"),
            ("arm_ppo", "arm_residual_ppo", "arm_residual_sac"), ("pid_ik",), "mpc"),
    ),
    "shifted": (
        Row("`Track-v0`", ("shift_track_fast.json", "shift_track_fast_mpc_estimated.json"),
            ("track_ppo",), ("pid", "mpc_estimated"),
            setting="faster targets: `target_period_range_s=(0.25, 1.5)`",
            names={"pid": "PID, filtered D + lead (re-tuned)"}),
        Row("`Track-v0`", ("shift_track_lag.json", "shift_track_lag_mpc_estimated.json"),
            ("track_ppo",), ("pid", "mpc_estimated"),
            setting="regulator lag: `regulator_lag_s=0.1` (the MPC's model has it)",
            names={"pid": "PID, filtered D + lead (re-tuned)"}),
        Row("`Track-v0`", ("shift_track_lag.json", "shift_track_lag_mpc_model_error.json"),
            ("track_ppo",), ("pid", "mpc_estimated"),
            setting="regulator lag 0.1 s, the MPC's model without it (`--model-set regulator_lag_s=0`)",
            names={"pid": "PID, filtered D + lead (re-tuned)"}),
        Row("`BendReachUncertain-v0`", ("shift_bend_uncertain_wide.json",),
            ("bend_uncertain_ppo", "bend_uncertain_ppo_nohistory"), ("identify", "pid"),
            setting="wider c: `randomize_compliance=(0.35, 2.5)`",
            names={"pid": "PID, nominal-c feed-forward (re-tuned)"}),
        Row("`BendReach-v0`", ("shift_bendreach_lag.json",), ("bendreach_ppo",), ("pid",),
            setting="regulator lag: `regulator_lag_s=0.1`", names={"pid": "PID (re-tuned)"}),
        Row("`ValveReach-v0`", ("shift_valvereach_range.json",), ("valvereach_ppo",), ("pid",),
            setting="targets outside training: `target_pressure_range=(0.05, 1.0)`",
            names={"pid": "PID relay (re-tuned)"}),
        Row("`ArmReach-v0`", ("shift_arm_compliance.json",), ("arm_residual_sac",), ("pid_ik",),
            setting="c unknown: `randomize_compliance=(0.8, 1.25)`"),
    ),
}
HEADER = ("| task | setting | best agent | best non-privileged baseline | agent − baseline (paired) "
          "| median | agent wins | verdict | privileged MPC |")


def returns(summary: dict) -> np.ndarray:
    """The per-episode returns of one policy's summary."""
    return np.array([e["return"] for e in summary["per_episode"]], dtype=float)


def paired(a, b) -> tuple[float, float, float, int, int]:
    """(mean of a - b, its 95 % half-width 1.96 s / sqrt(n), median, a's wins, n)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    ci = 1.96 * d.std(ddof=1) / math.sqrt(d.size) if d.size > 1 else math.inf
    return float(d.mean()), float(ci), float(np.median(d)), int((d > 0).sum()), int(d.size)


def verdict(mean: float, ci: float, wins: int, n: int) -> str:
    """"beats" where the paired interval excludes zero above it *and* most episodes are won,
    "loses" in the mirror case, "ties" otherwise."""
    if mean - ci > 0.0 and 2 * wins > n:
        return "beats"
    if mean + ci < 0.0 and 2 * wins < n:
        return "loses"
    return "ties"


def load_records(folder, files) -> dict:
    """{label: summary} of the policies in ``files`` (under ``folder``); files that are
    absent are skipped. ParameterError where two policies ran other seeds."""
    policies, seeds = {}, None
    for name in files:
        path = Path(folder) / name
        if not path.is_file():
            continue
        data = json.loads(path.read_text())
        for label, summary in data["policies"].items():
            s = [e["seed"] for e in summary["per_episode"]]
            if seeds is None:
                seeds = s
            elif s != seeds:
                raise ParameterError(f"{path}: policy {label!r} ran other seeds than the row's first")
            policies[label] = summary
    return policies


def _mean_ci(summary) -> str:
    r = returns(summary)
    ci = 1.96 * r.std(ddof=1) / math.sqrt(r.size) if r.size > 1 else math.inf
    return f"{r.mean():.3f} ± {ci:.3f}"


def _best(policies, labels):
    have = [k for k in labels if k in policies]
    return max(have, key=lambda k: returns(policies[k]).mean()) if have else None


def row_cells(row: Row, folder) -> list[str] | None:
    """The cells of ``row`` from the records in ``folder`` (None if it has no agent or no
    baseline recorded)."""
    policies = load_records(folder, row.files)
    agent, base = _best(policies, row.agents), _best(policies, row.baselines)
    if agent is None or base is None:
        return None
    a, b = returns(policies[agent]), returns(policies[base])
    mean, ci, med, wins, n = paired(a, b)
    v = verdict(mean, ci, wins, n)
    mpc = "-"
    if row.privileged and row.privileged in policies:
        s = policies[row.privileged]
        m2, c2, _, w2, n2 = paired(returns(s), b)
        ms = s.get("compute_ms_per_step")
        ms = "" if ms is None else f"{ms:.1f} ms/step; "
        mpc = f"{_mean_ci(s)} ({ms}MPC − baseline {m2:+.3f} ± {c2:.3f}, ahead in {w2} / {n2})"
    return [row.task, row.setting, f"{row.name(agent)} {_mean_ci(policies[agent])}",
            f"{row.name(base)} {_mean_ci(policies[base])}", f"{mean:+.3f} ± {ci:.3f}",
            f"{med:+.3f}", f"{wins} / {n}", f"**{v}**" if v != "ties" else "ties", mpc]


def render(table: str, folder) -> str:
    """The markdown of table ``table`` (a key of :data:`TABLES`) from the records in ``folder``."""
    lines = [HEADER, "|" + "---|" * (HEADER.count("|") - 1)]
    for row in TABLES[table]:
        cells = row_cells(row, folder)
        if cells is not None:
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _marker(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- report: {name} -->\n)(.*?)(<!-- /report: {name} -->)", re.S)


def write_page(page_text: str, folder) -> str:
    """``page_text`` with every table of :data:`TABLES` whose markers it has rewritten."""
    for name in TABLES:
        pattern = _marker(name)
        if pattern.search(page_text):
            table = render(name, folder)
            page_text = pattern.sub(lambda m: m.group(1) + table + "\n" + m.group(3), page_text)
    return page_text


def report(page, folder, check: bool = False) -> bool:
    """Write the tables into ``page`` (or, ``check``, only compare). True if the page
    already held what the records give."""
    page = Path(page)
    text = page.read_text()
    if not any(_marker(n).search(text) for n in TABLES):
        raise ParameterError(f"{page} has no '<!-- report: NAME -->' markers (NAME one of {', '.join(TABLES)})")
    new = write_page(text, folder)
    if not check and new != text:
        from pneugym.outputs import write_text

        write_text(page, new)
    return new == text
