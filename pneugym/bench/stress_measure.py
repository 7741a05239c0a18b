"""The stress runs (the *measure* layer): one case or one environment scenario, checked step by step.

:func:`run_case` advances a :class:`~pneugym.bench.stress_cases.StressCase` one control step
at a time and checks every law of :func:`pneugym.testing.check_stepper` after each
(:class:`CaseResult`: worst values and violations); :func:`run_env` rolls an environment under
adversarial actions (:class:`EnvResult`). :func:`measure` runs the whole budget of
``pneugym bench stress`` with progress bars.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from pneugym.bench.stress_cases import (
    ENV_SCENARIOS,
    NetworkCase,
    StressCase,
    adversarial_actions,
    apply_action,
    bad_actions,
    build_stepper,
    long_case,
    random_case,
    random_network_case,
    scenario_label,
    through_flow_case,
)
from pneugym.errors import ParameterError, SolverError
from pneugym.testing import GasLedger, StepperSnapshot, boundary_pressures, check_stepper, pressure_range


@dataclass
class CaseResult:
    """What one case measured (all floats are worst values over its steps)."""

    label: str
    group: str
    steps_run: int = 0
    violations: list = field(default_factory=list)
    mass_balance: float = 0.0          # |mass_balance_error()|: imbalance / initial mass
    mass_balance_handled: float = 0.0  # imbalance / (largest mass so far + gross inflow)
    newton_per_step: float = 0.0       # worst over control steps: iterations / attempts
    newton_per_accepted: float = 0.0   # worst over control steps: iterations / accepted
    excursion_pa: float = 0.0          # worst excursion beyond the global range, Pa
    excursion_rel: float = 0.0         # the same, as a multiple of the tolerance
    gas_gap_rel: float = 0.0           # gas_consistency_error() over rtol * pressure scale
    stepper_overshoot_pa: float = 0.0  # the stepper's own max_principle_overshoot
    rejected: int = 0
    steps: int = 0
    newton: int = 0
    solver_error: str | None = None
    exception: str | None = None       # an undocumented exception from advance()
    parameter_error: str | None = None
    truncated: bool = False            # stopped early by max_work
    seconds: float = 0.0

    def violate(self, step: int, name: str, detail: str) -> None:
        if len(self.violations) < 20:
            self.violations.append({"step": step, "invariant": name, "detail": detail})

    def absorb(self, step: int, check) -> None:
        """Record a :class:`pneugym.testing.StepCheck`: its violations and worst values."""
        for v in check.violations:
            self.violate(step, v.law, v.detail)
        self.mass_balance = max(self.mass_balance, check.mass_balance)
        self.mass_balance_handled = max(self.mass_balance_handled, check.mass_balance_handled)
        self.newton_per_step = max(self.newton_per_step, check.newton_per_attempt)
        self.newton_per_accepted = max(self.newton_per_accepted, check.newton_per_accepted)
        self.excursion_pa = max(self.excursion_pa, check.excursion_pa)
        self.excursion_rel = max(self.excursion_rel, check.excursion_rel)
        self.gas_gap_rel = max(self.gas_gap_rel, check.gas_gap_rel)


def run_case(case: StressCase, *, group: str | None = None, max_principle_slack: float = 1.0,
             max_work: int | None = None, progress=None) -> CaseResult:
    """Run ``case`` and check every law of :func:`pneugym.testing.check_stepper` after every
    control step, against the range of the initial state and of every boundary value so far.

    ``max_work`` (accepted + rejected internal steps) stops a case early, between control
    steps, once it has cost that much (``truncated`` is then set): a few corners of the
    space (2000 cells at rtol 1e-6 over 10 s steps) take 1e5 internal steps per control step.
    Besides the stepper's laws: ``exception`` (``advance`` raised something but SolverError),
    ``solver_error`` (a SolverError that does not name channel and time, or leaves a state
    that is not finite and above the floor) and ``valid_case`` (a ParameterError for a
    boundary value the case means to be valid).
    """
    res = CaseResult(case.label(), group or f"{case.model}/{case.backend}")
    t0 = time.perf_counter()
    try:
        st = build_stepper(case, max_principle_slack=max_principle_slack)
    except ParameterError as exc:  # a case generator bug: every case is meant to be valid
        res.parameter_error = str(exc)
        res.violate(0, "valid_case", f"construction raised ParameterError: {exc}")
        return res
    pa = float(st.p_atm[0])
    collapse = float(st.collapse[0])
    lo, hi = pressure_range(st.p)  # the range so far: initial state and boundary values
    ledger = GasLedger.start(st)

    def check(n, before, laws=None):
        res.absorb(n, check_stepper(st, before, bounds=(lo, hi), ledger=ledger, laws=laws,
                                    max_principle_slack=max_principle_slack, raise_on_violation=False))

    for n, action in enumerate(case.schedule):
        try:
            ramp_end = apply_action(st, case, action)
        except ParameterError as exc:
            res.parameter_error = str(exc)
            res.violate(n, "valid_case", f"set_inlet{action} raised ParameterError: {exc}")
            break
        lo, hi = pressure_range(np.stack([lo, hi], axis=1), boundary_pressures(st, ramp_end))
        before = StepperSnapshot.take(st)
        try:
            st.advance(case.dt, inlet_pressure_end=ramp_end)
        except SolverError as exc:
            res.solver_error = str(exc)
            msg = str(exc)
            if not ("channel" in msg and "t=" in msg):
                res.violate(n, "solver_error", f"message does not name channel and time: {msg}")
            p = st.p
            if not (np.all(np.isfinite(p)) and np.all(p + pa > 0) and np.all(p > collapse)):
                res.violate(n, "solver_error", "state after SolverError is not finite/above floor")
            # the state it leaves must still balance (a call advances all or nothing)
            check(n, before, laws=STATE_LAWS)
            break
        except Exception as exc:  # noqa: BLE001 -- anything else is undocumented
            res.exception = f"{type(exc).__name__}: {exc}"
            res.violate(n, "exception", f"advance raised {type(exc).__name__}: {exc}")
            break
        res.steps_run = n + 1
        check(n, before)
        if progress is not None:
            progress(1)
        w = st.work()
        if max_work is not None and w["steps"] + w["rejected_steps"] >= max_work:
            res.truncated = n + 1 < case.n_steps
            break
    w = st.work()
    res.rejected, res.steps, res.newton = w["rejected_steps"], w["steps"], w["newton_iterations"]
    res.stepper_overshoot_pa = float(st.max_principle_overshoot[0])
    res.seconds = time.perf_counter() - t0
    return res


def _network_pressures(st, net) -> np.ndarray:
    """Every cell's and free or held node's pressure, Pa gauge (public read-outs only)."""
    from pneugym.network.components import CHANNELS, Node, Tank

    parts = [np.asarray(st.channel_pressure(c.name), float) for c in net.of_type(*CHANNELS)]
    parts.append(np.array([st.node_pressure(c.name) for c in net.of_type(Node, Tank)], float))
    return np.concatenate(parts)


def run_network_case(case: NetworkCase, *, max_principle_slack: float = 1.0, max_work: int | None = None,
                     progress=None) -> CaseResult:
    """Run a random network and check after every control step: ``finite`` (pressures, gas,
    inflow), ``floor`` (absolute pressure > 0), ``max_principle`` (every cell and node inside
    the range of the rest state, the sources and the tanks' initial pressures, plus the
    tolerance of :func:`run_case`), ``mass_balance`` (gas - initial - source inflow <= 1e-10
    of the initial gas), ``gas_consistency`` (the stepper's relative gap <= rtol) and
    ``newton`` (iterations per attempt <= 2 NEWTON_MAX_ITER, counters never decrease);
    besides ``exception`` (anything but SolverError out of ``advance``) and ``valid_case``."""
    from pneugym.network.stepper import NetworkStepper
    from pneugym.testing.stepper_checks import MASS_BALANCE_LIMIT, NEWTON_PER_ATTEMPT_LIMIT, ROUNDOFF

    res = CaseResult(case.label(), "networks")
    t0 = time.perf_counter()
    try:
        net = case.network()
        st = NetworkStepper(net, rtol=case.rtol)
    except ParameterError as exc:
        res.parameter_error = str(exc)
        res.violate(0, "valid_case", f"construction raised ParameterError: {exc}")
        return res
    lo, hi = case.bounds()
    pa = float(net.gas.p_atm)
    before = st.stats()
    for n in range(case.n_steps):
        try:
            st.advance(case.dt)
        except SolverError as exc:
            res.solver_error = str(exc)
            break
        except Exception as exc:  # noqa: BLE001 -- anything else is undocumented
            res.exception = f"{type(exc).__name__}: {exc}"
            res.violate(n, "exception", f"advance raised {type(exc).__name__}: {exc}")
            break
        res.steps_run = n + 1
        p = _network_pressures(st, net)
        gas, inflow = st.total_gas(), st.source_inflow()
        if not (np.all(np.isfinite(p)) and math.isfinite(gas) and math.isfinite(inflow)):
            res.violate(n, "finite", "a pressure, the gas or the inflow is not finite")
            break
        if not np.all(p + pa > 0):
            res.violate(n, "floor", f"absolute pressure {float(np.min(p)) + pa:g} Pa <= 0")
        tol = max_principle_slack * case.rtol * max(abs(lo), abs(hi), 1.0) + ROUNDOFF * (np.max(np.abs(p)) + pa)
        excursion = float(max(np.max(p) - hi, lo - np.min(p), 0.0))
        res.excursion_pa = max(res.excursion_pa, excursion)
        res.excursion_rel = max(res.excursion_rel, excursion / tol)
        if excursion > tol:
            res.violate(n, "max_principle", f"a pressure is {excursion:.3g} Pa outside [{lo:g}, {hi:g}] Pa "
                                            f"(tolerance {tol:.3g} Pa)")
        mb = abs(st.mass_balance_error())
        res.mass_balance = max(res.mass_balance, mb)
        if not mb <= MASS_BALANCE_LIMIT:
            res.violate(n, "mass_balance", f"|mass_balance_error()| = {mb:.3g} > {MASS_BALANCE_LIMIT:g}")
        gap = st.gas_consistency_error() / case.rtol
        res.gas_gap_rel = max(res.gas_gap_rel, gap)
        if not gap <= 1.0:
            res.violate(n, "gas_consistency", f"gas_consistency_error() = {gap * case.rtol:.3g} > rtol")
        now = st.stats()
        if any(now[k] < before[k] for k in before):
            res.violate(n, "newton", f"a counter decreased: {before} -> {now}")
        attempts = (now["steps"] - before["steps"]) + (now["rejected"] - before["rejected"])
        per = (now["newton_iterations"] - before["newton_iterations"]) / max(1, attempts)
        res.newton_per_step = max(res.newton_per_step, per)
        res.newton_per_accepted = max(res.newton_per_accepted, float(now["max_newton_per_step"]))
        if per > NEWTON_PER_ATTEMPT_LIMIT:
            res.violate(n, "newton", f"{per:.3g} Newton iterations per step attempt > {NEWTON_PER_ATTEMPT_LIMIT}")
        before = now
        if progress is not None:
            progress(1)
        if max_work is not None and now["steps"] + now["rejected"] >= max_work:
            res.truncated = n + 1 < case.n_steps
            break
    s = st.stats()
    res.rejected, res.steps, res.newton = s["rejected"], s["steps"], s["newton_iterations"]
    res.seconds = time.perf_counter() - t0
    return res


#: The laws of the state a SolverError leaves (all but ``newton``: the step did not finish).
STATE_LAWS = ("finite", "floor", "max_principle", "mass_balance", "mass_balance_handled", "gas_consistency")


@dataclass
class EnvResult:
    label: str
    steps_run: int = 0
    episodes: int = 0
    violations: list = field(default_factory=list)
    bad_rejected: int = 0
    solver_work: int = 0
    seconds: float = 0.0

    def violate(self, step, name, detail):
        if len(self.violations) < 20:
            self.violations.append({"step": step, "invariant": name, "detail": detail})


def run_env(env_id: str, n_steps: int, style: str, seed: int = 0, settings: dict | None = None,
            bad_every: int = 500, progress=None, label: str | None = None) -> EnvResult:
    """Roll ``env_id`` for ``n_steps`` under ``style`` actions; check obs, reward and info.

    Every ``bad_every`` steps the env is also offered the actions it must refuse
    (:func:`bad_actions`): each must raise ValueError and leave the env usable. Any other
    exception from ``step`` / ``reset`` is a violation, as is a non-finite observation,
    reward or info value, an observation outside the observation space, or reward terms
    that do not sum to the reward.
    """
    import gymnasium as gym

    import pneugym.envs  # noqa: F401  (registers the ids)

    settings = settings or {}
    tag = ",".join(f"{k}={v}" for k, v in settings.items())
    res = EnvResult(label or (f"{env_id.split('/')[-1]} {style}" + (f" [{tag}]" if tag else "")))
    t0 = time.perf_counter()
    env = gym.make(env_id, **settings)
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    try:
        obs, info = env.reset(seed=seed)
        res.episodes = 1
        _check_obs(res, 0, obs, env.observation_space)
        for k, a in enumerate(adversarial_actions(env.action_space, rng, n_steps, style)):
            if bad_every and k % bad_every == bad_every // 2:
                for bad in bad_actions(env.action_space):
                    try:
                        env.step(bad)
                    except ValueError:
                        res.bad_rejected += 1
                    except Exception as exc:  # noqa: BLE001
                        res.violate(k, "bad_action", f"{bad!r}: {type(exc).__name__} (not ValueError): {exc}")
                    else:
                        res.violate(k, "bad_action", f"action {bad!r} accepted without ValueError")
            try:
                obs, reward, term, trunc, info = env.step(a)
            except Exception as exc:  # noqa: BLE001
                res.violate(k, "exception", f"step({a!r}) raised {type(exc).__name__}: {exc}")
                break
            res.steps_run = k + 1
            _check_obs(res, k, obs, env.observation_space)
            if not (isinstance(reward, (float, int, np.floating)) and math.isfinite(reward)):
                res.violate(k, "reward", f"reward {reward!r} not a finite number")
            terms = [v for key, v in info.items() if key.startswith("reward_")]
            if terms and not math.isclose(sum(terms), reward, rel_tol=1e-12, abs_tol=1e-12):
                res.violate(k, "reward", f"reward terms {terms} do not sum to {reward}")
            for key, v in info.items():
                if isinstance(v, (float, np.floating, np.ndarray)) and not np.all(np.isfinite(v)):
                    res.violate(k, "info", f"info[{key!r}] = {v}")
            if progress is not None:
                progress(1)
            if term or trunc:
                res.solver_work += sum(info.get("fluid_work", {}).values())
                obs, info = env.reset()
                res.episodes += 1
                _check_obs(res, k, obs, env.observation_space)
    except Exception as exc:  # noqa: BLE001 -- e.g. reset raising
        res.violate(res.steps_run, "exception", f"{type(exc).__name__}: {exc}")
    finally:
        env.close()
    res.seconds = time.perf_counter() - t0
    return res


def _check_obs(res, k, obs, space):
    if not np.all(np.isfinite(obs)):
        res.violate(k, "observation", f"non-finite observation {obs}")
    elif not space.contains(obs):
        res.violate(k, "observation", f"observation outside observation_space: {obs}")



@dataclass
class Measured:
    """Everything one stress run measured: the fluid cases, the env scenarios, the failing
    cases (their summaries and schedules, for a rerun) and the wall time (s)."""

    results: list = field(default_factory=list)
    env_results: list = field(default_factory=list)
    failing_cases: list = field(default_factory=list)
    seconds: float = 0.0

    def record(self, case: StressCase, r: CaseResult) -> None:
        self.results.append(r)
        if r.violations or r.solver_error:
            self.failing_cases.append({**case.summary(), "label": r.label, "schedule":
                                       list(case.schedule) if case.n_steps <= 100 else "(long)"})


def measure(*, n_cases: int, n_steps: int, n_long: int, long_steps: int, env_steps: int,
            max_cells: int, max_work: int, seed: int, n_networks: int = 0) -> Measured:
    """The budget of ``pneugym bench stress``: ``n_cases`` random cases of ``n_steps`` control
    steps (grids up to ``max_cells``, each stopped after ``max_work`` internal steps),
    ``n_long`` long runs of ``long_steps`` (the last the through-flow run when there are two
    or more), ``n_networks`` random networks of ``n_steps`` control steps and ``env_steps``
    steps of every env scenario; all drawn from ``seed`` (the networks from their own stream,
    so adding them changes no other case)."""
    from tqdm import tqdm

    rng = np.random.default_rng(seed)
    started = time.perf_counter()
    out = Measured()
    # three progress bars: random cases (one tick a case), long runs and environments
    # (one tick a step)
    with tqdm(total=n_cases, unit="case", desc="random cases", mininterval=0.5) as bar:
        for _ in range(n_cases):
            case = random_case(rng, n_steps, max_cells=max_cells)
            bar.set_postfix_str(f"{case.model}/{case.backend} {case.cells} cells", refresh=False)
            out.record(case, run_case(case, max_work=max_work))
            bar.update(1)
    if n_long:
        with tqdm(total=n_long * long_steps, unit="step", desc="long runs", mininterval=0.5,
                  unit_scale=True) as bar:
            for k in range(n_long):
                through = n_long >= 2 and k == n_long - 1
                case = through_flow_case(long_steps) if through else long_case(rng, long_steps)
                r = run_case(case, group="through-flow" if through else "long runs",
                             progress=bar.update)
                bar.update(case.n_steps - r.steps_run)
                out.record(case, r)
    if n_networks:
        net_rng = np.random.default_rng([seed, 16])
        with tqdm(total=n_networks, unit="network", desc="random networks", mininterval=0.5) as bar:
            for _ in range(n_networks):
                case = random_network_case(net_rng, n_steps)
                out.record(case, run_network_case(case, max_work=max_work))
                bar.update(1)
    if env_steps:
        with tqdm(total=env_steps * len(ENV_SCENARIOS), unit="step", desc="environments",
                  mininterval=0.5, unit_scale=True) as bar:
            for k, (env_id, style, settings) in enumerate(ENV_SCENARIOS):
                bar.set_postfix_str(scenario_label(k), refresh=False)
                e = run_env(env_id, env_steps, style, seed=seed + k, settings=settings,
                            progress=bar.update, label=scenario_label(k))
                bar.update(env_steps - e.steps_run)
                out.env_results.append(e)
    out.seconds = time.perf_counter() - started
    return out
