"""The one configuration of the reach tasks: :class:`PneuConfig` (frozen, validated).

Every setting of :mod:`pneugym.envs` lives here, with its default, its unit and its check;
the environments' docstrings quote these defaults and ``tests/envs`` checks they agree.
Domain randomisation is described by :class:`PneuConfig`'s four ``randomize_*`` ranges and
applied per episode by :func:`sample_domain`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from pneugym import DEFAULT_EPISODE_STEPS  # noqa: F401 - 6 s at 0.05 s, the registered limit
from pneugym.errors import ParameterError, check_choice, check_int, check_nonnegative, check_positive, check_range
from pneugym.fluid import DEFAULT_VALVE_CONDUCTANCE, BladderActuator, Gas
from pneugym.mechanics import DEFAULT_COMPLIANCE_RAD_PER_PA

FLUID_MODELS = ("resolved", "longwave")
MECHANICS_MODES = ("kinematic", "dynamic")
#: "tip" and "supply" have no pressure sensor in the actuator (BendReach, ValveReach, Track).
OBSERVATION_SETS = ("none", "end", "all", "tip", "supply")
CAMERAS = ("bend", "side")
COMPLIANCE_SCALINGS = ("fixed", "inverse_stiffness")
#: ArmReach's own keyword arguments beside the PneuConfig settings (the [arm] table of a
#: settings file, docs/configuration.md).
ARM_ARGUMENTS = ("segment_lengths_m", "actuation", "residual_scale")

#: Largest total bend N c p_max (rad) a config may ask for, with the largest compliance its
#: randomisation allows: two full turns. Beyond it a chain of links winds over itself, and a
#: huge c would put inf in the observation bounds.
MAX_TOTAL_BEND_RAD = 4.0 * math.pi
#: Wall of the Fig. 4 actuator, E w (Pa m): the stiffness that c = 3 deg/bar belongs to.
REFERENCE_WALL_STIFFNESS_PA_M = 10e6 * 5e-6
#: Smallest and largest p_max_pa (Pa gauge) the solver and the rewards are checked at.
P_MAX_RANGE_PA = (1e2, 1e6)
#: Allowed range of each domain-randomisation factor, where the solver is tested at every
#: corner (with p_max_pa at both ends). A wall softer than 0.03 E at 10 bar swells beyond
#: what the Newton iteration follows (and far beyond where the thin-shell law holds).
RANDOMIZE_RANGES = {"pi_e": (0.03, 1e2), "pi_p": (1e-2, 1e2), "viscosity": (1e-2, 1e2),
                    "compliance": (1e-2, 1e2)}

#: Names of the domain-randomisation factors, in the order of ``info["domain_factors"]``.
DOMAIN_FACTORS = ("pi_e", "pi_p", "viscosity", "compliance")

DEFAULT_P_MAX_PA = 1.0e5          # 1 bar gauge: the paper's Fig. 4 inlet step (docs/model.md C4)
DEFAULT_CONTROL_PERIOD_S = 0.05   # 20 Hz; see the environments' docstrings for why


def _pair(name: str, value, low=0.0, high=math.inf, *, low_open=True, unit=""):
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a (low, high) pair of numbers, got {value!r}") from None
    check_range(f"{name}[0]", a, low, high, low_open=low_open, unit=unit)
    check_range(f"{name}[1]", b, low, high, low_open=low_open, unit=unit)
    if a > b:
        raise ParameterError(f"{name} must have low <= high, got {value!r}")
    return (a, b)


@dataclass(frozen=True)
class PneuConfig:
    """Everything that defines a reach task (SI units; defaults = the paper's Fig. 4 actuator).

    Parameters
    ----------
    actuator : BladderActuator
        Channel geometry and wall (Eq. 18); default the paper's Fig. 4 actuator: 0.1 m,
        10 bladders, r_channel 50 um, r_bladder 1 mm, walls 5 um, E = 10 MPa.
    gas : Gas
        Viscosity (Pa s) and atmospheric pressure (Pa absolute); default air, 1 bar.
    fluid_model : "resolved" | "longwave"
        "resolved" = Eq. 11/17 with every radius jump on a face (one cell per bladder,
        ``cells_per_channel`` per connecting channel: 30 cells by default);
        "longwave" = the averaged Eq. 20-23 on a uniform grid (40 cells), within ~1e-3 p_max
        of its converged solution when the inlet jumps every control step; the long-wave
        model itself is then up to 8e-2 p_max (mean 1.4e-2, largest at the inlet) from the
        resolved one, so a finer grid buys little. Measured by ``pneugym bench env``
        (accuracy table) and checked in ``tests/envs/test_env_accuracy.py``.
    cells_per_channel : int in [1, 64]
        Resolved model: cells per connecting channel; default 2. Its spatial error in the
        bladder pressures is 3e-5 p_max with the inlet jumping every control step (measured
        against 32 cells per channel), a fifth of what rtol 1e-3 allows in time; 4 cells give
        4e-6 at 1.4x the solver cost (what ``rtol`` <= 1e-4 needs), 1 cell 2e-4.
    rtol : float in [1e-8, 1e-1]
        Relative local-error tolerance of the fluid stepper; default 1e-3, which keeps the
        bladder pressures within about 2e-4 p_max of a converged solution even when the
        inlet jumps every control step (measured; 1e-4 gives ~3e-5 at 2x the cost, ~2e-5
        with ``cells_per_channel=4``).
    mechanics : "kinematic" | "dynamic"
        kinematic: the chain takes the Eq. 19 pose of the current bladder pressures (pure
        numpy; MuJoCo only for frames); dynamic: a MuJoCo chain with position actuators
        follows those angles with inertia (one MuJoCo model per environment).
    compliance_rad_per_pa : float > 0
        c of Eq. 19, rad per Pa of bladder gauge pressure (default 3 deg/bar, docs/model.md C5).
        c is a property of the bending layer, given, not derived: by default it does not
        change with the wall's Young's modulus or thickness (``actuator.youngs``,
        ``w_bladder``), which change only the flow (the bladders' swelling and so the
        timing). At most ``MAX_TOTAL_BEND_RAD`` (4 pi) of total bend N c p_max.
    compliance_scaling : "fixed" | "inverse_stiffness"
        "fixed" (default): c as given. "inverse_stiffness": c is the compliance of the
        Fig. 4 wall and scales as c E0 w0 / (E w) with the actuator's wall (E0 w0 = 10 MPa
        x 5 um; E = ``youngs``, w = ``w_bladder``), and with each episode's randomised E.
    observation : "none" | "end" | "all" | "tip" | "supply"
        Pressure sensors in the observation: none, the far end only, or every bladder;
        "tip" (no pressure at all) and "supply" (the inlet sensor and the inlet flow only)
        for BendReach, ValveReach, Track and ArmReach (one per segment inlet).
    p_max_pa : float in [1e2, 1e6]
        Top of the inlet pressure range (Pa gauge): action +1 of BendReach, the supply of
        ValveReach, and the normaliser of every pressure in the observation. At most 10 bar:
        beyond that the thin-shell law (Eq. 12) would have the default bladders swell more
        than 200-fold, far outside where the model means anything.
    control_period_s : float > 0
        Time between actions (s): one ``step`` advances the fluid by this much.
    regulator_lag_s : float >= 0
        BendReach only: first-order lag of the pressure regulator (s); 0 = ideal regulator.
    valve_conductance_m3 : float > 0
        ValveReach only: conductance G of the valve (m^3, see :class:`FluidStepper`).
    target_pressure_range : (low, high), fractions of p_max in (0, 1]
        The target is the steady tip pose of a uniform pressure u * p_max, u ~ U(low, high).
    distance_weight, gas_weight : float >= 0
        Weights of the reward terms (see the environments' docstrings).
    randomize_pi_e, randomize_pi_p, randomize_viscosity, randomize_compliance : (low, high)
        Domain randomisation: at each reset a factor s ~ log-uniform(low, high) scales
        Pi_E = E w / (p_in r) through Young's modulus (E -> s E), Pi_P = p_atm / p_in
        through the atmospheric pressure (p_atm -> s p_atm), the gas viscosity (mu -> s mu)
        and the bladder compliance (c -> s c). Default (1, 1) each: no randomisation.
        ArmReach draws one set of factors per arm, the same for all its segments.
        Allowed (``RANDOMIZE_RANGES``, where the solver is tested at every corner): Pi_E
        factors in [0.03, 100], the others in [0.01, 100].
    frame_stack : int in [1, 64]
        The observation is the last ``frame_stack`` frames, oldest first (1 = the current
        one only); every task.
    target_period_range_s : (low, high), s
        Track: the periods of the target signal's sinusoids are drawn log-uniformly in it.
    fluid_parallel : bool
        Spread the batch's channels over numba threads in each solver call (vector
        environments). Default False: serial, because the threaded loop falls far behind
        the serial one as soon as another process keeps a core busy (measured 8k vs 22k
        env-steps/s with one busy core, 16 envs; see docs/threads.md) for a small gain on
        an idle machine. Results are the same bit for bit either way.
    render_width, render_height : int
        Frame size (px) of ``render_mode="rgb_array"``.
    camera : "bend" | "side"
        Fixed camera of the chain scene ("bend" frames every bend toward +y).
    """

    actuator: BladderActuator = BladderActuator()
    gas: Gas = Gas()
    fluid_model: str = "resolved"
    cells_per_channel: int = 2
    rtol: float = 1e-3
    mechanics: str = "kinematic"
    compliance_rad_per_pa: float = DEFAULT_COMPLIANCE_RAD_PER_PA
    compliance_scaling: str = "fixed"
    observation: str = "all"
    p_max_pa: float = DEFAULT_P_MAX_PA
    control_period_s: float = DEFAULT_CONTROL_PERIOD_S
    regulator_lag_s: float = 0.0
    valve_conductance_m3: float = DEFAULT_VALVE_CONDUCTANCE
    target_pressure_range: tuple[float, float] = (0.1, 0.9)
    distance_weight: float = 1.0
    gas_weight: float = 0.1
    randomize_pi_e: tuple[float, float] = (1.0, 1.0)
    randomize_pi_p: tuple[float, float] = (1.0, 1.0)
    randomize_viscosity: tuple[float, float] = (1.0, 1.0)
    randomize_compliance: tuple[float, float] = (1.0, 1.0)
    frame_stack: int = 1
    target_period_range_s: tuple[float, float] = (0.5, 3.0)
    fluid_parallel: bool = False
    render_width: int = 480
    render_height: int = 480
    camera: str = "bend"

    def __post_init__(self):
        from pneugym.envs import settings

        set_ = object.__setattr__
        # a table of fields (from a file, --set or JSON) becomes the object, fields checked
        if isinstance(self.actuator, dict):
            set_(self, "actuator", settings.actuator_from_dict(self.actuator, "PneuConfig"))
        if isinstance(self.gas, dict):
            set_(self, "gas", settings.gas_from_dict(self.gas, "PneuConfig"))
        if not isinstance(self.actuator, BladderActuator):
            raise ParameterError(f"actuator must be a pneugym.fluid.BladderActuator or a table of "
                                 f"its fields, got {type(self.actuator).__name__}")
        if not isinstance(self.gas, Gas):
            raise ParameterError(f"gas must be a pneugym.fluid.Gas or a table of its fields, got "
                                 f"{type(self.gas).__name__}")
        check_choice("fluid_model", self.fluid_model, FLUID_MODELS)
        set_(self, "cells_per_channel", check_int("cells_per_channel", self.cells_per_channel, 1, 64))
        set_(self, "rtol", check_range("rtol", self.rtol, 1e-8, 1e-1))
        check_choice("mechanics", self.mechanics, MECHANICS_MODES)
        set_(self, "compliance_rad_per_pa",
             check_positive("compliance_rad_per_pa", self.compliance_rad_per_pa, "rad/Pa"))
        check_choice("observation", self.observation, OBSERVATION_SETS)
        check_choice("compliance_scaling", self.compliance_scaling, COMPLIANCE_SCALINGS)
        set_(self, "p_max_pa", check_range("p_max_pa", self.p_max_pa, *P_MAX_RANGE_PA,
                                           unit="Pa gauge"))
        set_(self, "control_period_s",
             check_range("control_period_s", self.control_period_s, 1e-4, 10.0, unit="s"))
        set_(self, "regulator_lag_s",
             check_range("regulator_lag_s", self.regulator_lag_s, 0.0, 1e3, unit="s"))
        set_(self, "valve_conductance_m3",
             check_positive("valve_conductance_m3", self.valve_conductance_m3, "m^3"))
        set_(self, "target_pressure_range",
             _pair("target_pressure_range", self.target_pressure_range, 0.0, 1.0,
                   unit="(fraction of p_max)"))
        set_(self, "distance_weight", check_nonnegative("distance_weight", self.distance_weight))
        set_(self, "gas_weight", check_nonnegative("gas_weight", self.gas_weight))
        for name in DOMAIN_FACTORS:
            field = f"randomize_{name}"
            set_(self, field, _pair(field, getattr(self, field), *RANDOMIZE_RANGES[name],
                                    low_open=False))
        set_(self, "frame_stack", check_int("frame_stack", self.frame_stack, 1, 64))
        set_(self, "target_period_range_s",
             _pair("target_period_range_s", self.target_period_range_s, 1e-2, 1e3, low_open=False,
                   unit="s"))
        if not isinstance(self.fluid_parallel, (bool, np.bool_)):
            raise ParameterError(f"fluid_parallel must be true or false, got {self.fluid_parallel!r}")
        set_(self, "fluid_parallel", bool(self.fluid_parallel))
        for name in ("render_width", "render_height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 16 <= value <= 4096:
                raise ParameterError(f"{name} must be an integer in [16, 4096] px, got {value!r}")
            set_(self, name, int(value))
        check_choice("camera", self.camera, CAMERAS)
        bend = self.n_bladders * self.largest_compliance() * self.p_max_pa
        if not bend <= MAX_TOTAL_BEND_RAD:
            raise ParameterError(
                f"compliance_rad_per_pa: the largest total bend N c p_max must be <= 4 pi rad "
                f"(MAX_TOTAL_BEND_RAD), got {bend:.3g} rad (N = {self.n_bladders}, c = "
                f"{self.largest_compliance():.3g} rad/Pa at most with compliance_scaling and "
                f"randomize_compliance, p_max = {self.p_max_pa:g} Pa)")
        # The collapse limit (docs/model.md C9) can only rise toward 0 with a softer wall; the
        # lowest boundary pressure used is 0 (vent), so every Young's factor > 0 is safe.
        # A randomised p_atm must stay positive: ensured by the (0, high] check above.
        if self.mechanics == "dynamic":
            self.chain_substeps()  # raises if the period is not a multiple of the timestep

    # -- derived ------------------------------------------------------------------------
    @property
    def n_bladders(self) -> int:
        return self.actuator.n_bladders

    @property
    def length_m(self) -> float:
        """Actuator length L (m): the distance unit of the observation and the reward."""
        return self.actuator.length

    @property
    def compliance(self) -> float:
        """c of Eq. 19 (rad/Pa) of this actuator, after ``compliance_scaling``."""
        if self.compliance_scaling == "fixed":
            return self.compliance_rad_per_pa
        wall = self.actuator.youngs * self.actuator.w_bladder
        return self.compliance_rad_per_pa * REFERENCE_WALL_STIFFNESS_PA_M / wall

    def episode_compliance(self, youngs_factor: float, compliance_factor: float) -> float:
        """c (rad/Pa) of an episode whose domain factors scale E and c."""
        stiffness = youngs_factor if self.compliance_scaling == "inverse_stiffness" else 1.0
        return self.compliance * compliance_factor / stiffness

    def largest_compliance(self) -> float:
        """The largest c (rad/Pa) the randomisation can draw."""
        return self.episode_compliance(self.randomize_pi_e[0], self.randomize_compliance[1])

    @property
    def randomized(self) -> bool:
        """True when any randomisation range is not the single point (1, 1)."""
        return any(getattr(self, f"randomize_{n}") != (1.0, 1.0) for n in DOMAIN_FACTORS)

    def chain_substeps(self) -> int:
        """MuJoCo steps per control period in dynamic mode (ParameterError if not whole)."""
        from pneugym.chain.builder import DEFAULT_TIMESTEP_S

        n = round(self.control_period_s / DEFAULT_TIMESTEP_S)
        if n < 1 or abs(n * DEFAULT_TIMESTEP_S - self.control_period_s) > 1e-9:
            raise ParameterError(
                f"control_period_s must be a multiple of the MuJoCo timestep "
                f"{DEFAULT_TIMESTEP_S:g} s in mechanics='dynamic', got {self.control_period_s:g}")
        return n

    def replace(self, **changes) -> "PneuConfig":
        """A copy with ``changes`` (validated again)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_file(cls, path, overrides=()) -> "PneuConfig":
        """The config of a TOML configuration file (docs/configuration.md), with optional
        ``"section.field=value"`` overrides on top."""
        from pneugym.envs import settings

        return settings.config_from_settings(settings.settings_from_cli(path, list(overrides)),
                                             str(path))


def make_config(config: PneuConfig | None = None, config_file=None, **overrides) -> PneuConfig:
    """``config`` (default ``PneuConfig()``, or that of ``config_file``) with keyword
    ``overrides`` of its fields.

    This is what ``gymnasium.make(id, **kwargs)`` goes through: unknown names raise a
    ParameterError listing the valid ones; ``actuator`` and ``gas`` may be tables (dicts)
    of their fields.
    """
    from pneugym.envs import settings

    if config is not None and config_file is not None:
        raise ParameterError("give config or config_file, not both")
    if config_file is not None:
        config = PneuConfig.from_file(config_file)
    if config is None:
        config = PneuConfig()
    elif not isinstance(config, PneuConfig):
        raise ParameterError(f"config must be a PneuConfig, got {type(config).__name__}")
    names = {f.name for f in dataclasses.fields(PneuConfig)}
    unknown = sorted(set(overrides) - names)
    for name in ("actuator", "gas"):  # a table overrides fields of the base's object
        if not unknown and isinstance(overrides.get(name), dict):
            base = dataclasses.asdict(getattr(config, name))
            overrides[name] = settings.check_settings({name: overrides[name]}, "gym.make")[name]
            overrides[name] = {**base, **overrides[name]}
    arm_only = [n for n in unknown if n in settings.section_fields("arm")]
    if arm_only:
        raise ParameterError(f"{', '.join(arm_only)}: an argument of PneuGym/ArmReach only ([arm] table)")
    if unknown:
        raise ParameterError(f"unknown setting(s) {', '.join(unknown)}; valid settings: "
                             f"{', '.join(sorted(names))}")
    return dataclasses.replace(config, **overrides) if overrides else config


def sample_domain(config: PneuConfig, rng: np.random.Generator) -> np.ndarray:
    """Factors (pi_e, pi_p, viscosity, compliance) for one episode, each log-uniform.

    Draws nothing from ``rng`` (and returns ones) when the config randomises nothing.
    """
    if not config.randomized:
        return np.ones(len(DOMAIN_FACTORS))
    lo = np.log([getattr(config, f"randomize_{n}")[0] for n in DOMAIN_FACTORS])
    hi = np.log([getattr(config, f"randomize_{n}")[1] for n in DOMAIN_FACTORS])
    return np.exp(lo + (hi - lo) * rng.random(len(DOMAIN_FACTORS)))
