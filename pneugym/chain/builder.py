"""Build the MuJoCo model of the bending actuator: a planar chain of N links, one per bladder.

The scene comes from the template ``models/chain.xml`` (drawn for a 1 m chain and scaled
here); the links, joints, ``tip`` site, ``side`` and ``bend`` cameras, actuators and obstacles
are added with ``mujoco.MjSpec``.  Names: bodies ``link{i}``, hinges ``joint{i}``, geoms
``bladder{i}``, position actuators ``act{i}`` (dynamic mode only), obstacle geoms
``obstacle{j}``; i = 0..N-1 from the base.

World frame: the base sits at (0, 0, base height); the chain lies along +x at rest and bends
in the world x-z plane.  Chain-plane coordinates (x, y) of :mod:`pneugym.mechanics` are world
(x - x_base, z - z_base).  Every hinge axis is world -y, so a positive joint angle turns the
next link from +x toward +z (positive pressure bends the chain up, against gravity).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from pneugym.errors import ParameterError, check_choice, check_finite, check_int, check_nonnegative, check_positive
from pneugym.resources import shipped

MODES = ("kinematic", "dynamic")
TEMPLATE_NAME = "chain.xml"

DEFAULT_LINK_LENGTH_M = 0.01        # 10 links -> the paper's 10 cm actuator
DEFAULT_DENSITY_KG_M3 = 1100.0      # silicone-like
DEFAULT_TIMESTEP_S = 0.002
RADIUS_PER_CHAIN_LENGTH = 0.04      # default link radius = 4 % of the chain length
SAG_FRACTION = 2e-3                 # default kp: gravity sags the tip by <= 0.2 % of a link
NATURAL_FREQUENCY_RAD_S = 40.0      # default armature: sqrt(kp / armature) = 40 rad/s
DAMPING_RATIO = 1.0                 # default damping: critical for kp and armature alone
CAMERA_FOVY_DEG = 45.0
CAMERA_MARGIN = 1.1                 # "side" frames a disc of radius 1.1 L around the base
# "bend" frames the square [-0.35 L, 1.05 L]^2 (chain plane, base at 0): every uniform bend
# toward +y, from straight to fully curled, lies in it.
BEND_VIEW_CENTER = (0.35, 0.35)
BEND_VIEW_HALF = 0.7 * 1.05


def template_path() -> Path:
    """Absolute path of the shipped ``models/chain.xml``."""
    return shipped("model", TEMPLATE_NAME)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box obstacle in the chain plane, relative to the base (m).

    ``center_m`` = (x, y) and ``half_size_m`` = (half extent along x, along y); it spans the
    chain's thickness in the third direction, so links in dynamic mode collide with it.
    """

    center_m: tuple[float, float]
    half_size_m: tuple[float, float]

    def __post_init__(self):
        c = np.asarray(check_finite("center_m", self.center_m), dtype=float)
        h = np.asarray(check_positive("half_size_m", self.half_size_m, "m"), dtype=float)
        if c.shape != (2,) or h.shape != (2,):
            raise ParameterError("Box center_m and half_size_m must each be (x, y) pairs, got "
                                 f"{self.center_m!r} and {self.half_size_m!r}")
        object.__setattr__(self, "center_m", (float(c[0]), float(c[1])))
        object.__setattr__(self, "half_size_m", (float(h[0]), float(h[1])))


@dataclass(frozen=True)
class ChainConfig:
    """Everything that defines the chain model; ``None`` gains are derived (see default_gains).

    Parameters
    ----------
    n_links : int >= 1             number of links = bladders
    link_length_m : float > 0      length of one link (m)
    mode : "kinematic" | "dynamic" kinematic: pose set directly; dynamic: actuators + mj_step
    link_radius_m : float > 0      capsule radius (m); default 4 % of the chain length
    density_kg_m3 : float > 0      link mass = density * pi r^2 l (cylinder part only)
    kp_nm_per_rad : float > 0      position-actuator stiffness per joint (N m/rad)
    damping_nms_per_rad : >= 0     joint damping (N m s/rad), integrated implicitly
    armature_kgm2 : float >= 0     joint armature (kg m^2): sets the time scale, not the weight
    timestep_s : float > 0         MuJoCo timestep (s)
    obstacles : tuple of Box       boxes in the chain plane (only dynamic mode feels them)
    """

    n_links: int
    link_length_m: float = DEFAULT_LINK_LENGTH_M
    mode: str = "kinematic"
    link_radius_m: float | None = None
    density_kg_m3: float = DEFAULT_DENSITY_KG_M3
    kp_nm_per_rad: float | None = None
    damping_nms_per_rad: float | None = None
    armature_kgm2: float | None = None
    timestep_s: float = DEFAULT_TIMESTEP_S
    obstacles: tuple[Box, ...] = field(default=())

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "n_links", check_int("n_links", self.n_links, low=1))
        set_(self, "link_length_m", check_positive("link_length_m", self.link_length_m, "m"))
        set_(self, "mode", check_choice("mode", self.mode, MODES))
        if self.link_radius_m is None:
            set_(self, "link_radius_m", RADIUS_PER_CHAIN_LENGTH * self.chain_length_m)
        set_(self, "link_radius_m", check_positive("link_radius_m", self.link_radius_m, "m"))
        set_(self, "density_kg_m3", check_positive("density_kg_m3", self.density_kg_m3, "kg/m^3"))
        set_(self, "timestep_s", check_positive("timestep_s", self.timestep_s, "s"))
        kp, damping, armature = default_gains(self.n_links, self.link_length_m, self.link_mass_kg,
                                              kp_nm_per_rad=self.kp_nm_per_rad)
        for name, value, auto, check in (
            ("kp_nm_per_rad", self.kp_nm_per_rad, kp, check_positive),
            ("damping_nms_per_rad", self.damping_nms_per_rad, damping, _check_nonneg),
            ("armature_kgm2", self.armature_kgm2, armature, _check_nonneg),
        ):
            set_(self, name, auto if value is None else check(name, value))
        obstacles = tuple(self.obstacles)
        for j, box in enumerate(obstacles):
            if not isinstance(box, Box):
                raise ParameterError(f"obstacles[{j}] must be a pneugym.chain.Box, got {box!r}")
        set_(self, "obstacles", obstacles)

    @property
    def chain_length_m(self) -> float:
        return self.n_links * self.link_length_m

    @property
    def link_mass_kg(self) -> float:
        """density * pi r^2 l (kg): the cylinder part, so overlapping caps are not counted twice."""
        return self.density_kg_m3 * math.pi * self.link_radius_m ** 2 * self.link_length_m


def _check_nonneg(name, value):
    return check_nonnegative(name, value)


def default_gains(n_links: int, link_length_m: float, link_mass_kg: float, *,
                  gravity_m_s2: float = 9.81, kp_nm_per_rad: float | None = None):
    """(kp N m/rad, damping N m s/rad, armature kg m^2) used when the config leaves them None.

    kp: with equal joint stiffness, the small-angle gravity sag of the tip of a horizontal
    chain is m g l^2 / (2 kp) * (N (N+1) / 2)^2; kp is chosen so that this is SAG_FRACTION
    of one link.  armature = kp / w0^2 (w0 = NATURAL_FREQUENCY_RAD_S) dominates the small links'
    own inertia, so every joint responds on the same ~1/w0 time scale; damping = 2 zeta kp / w0
    makes that response critically damped.  An explicit ``kp_nm_per_rad`` keeps w0 and zeta.
    """
    n = n_links
    if kp_nm_per_rad is None:
        kp = link_mass_kg * gravity_m_s2 * link_length_m * (n * (n + 1) / 2) ** 2 / (
            2 * SAG_FRACTION)
    else:
        kp = float(check_positive("kp_nm_per_rad", kp_nm_per_rad, "N m/rad"))
    armature = kp / NATURAL_FREQUENCY_RAD_S ** 2
    damping = 2 * DAMPING_RATIO * math.sqrt(kp * armature)
    return kp, damping, armature


def camera_distance_m(half_height_m: float, fovy_deg: float = CAMERA_FOVY_DEG) -> float:
    """Distance from the chain plane at which a camera sees +-``half_height_m`` vertically."""
    return half_height_m / math.tan(math.radians(fovy_deg) / 2)


def _add_camera(spec, name, base_pos, center, half_height_m):
    cam = spec.worldbody.add_camera(name=name, fovy=CAMERA_FOVY_DEG)
    cam.pos = base_pos + [center[0], -camera_distance_m(half_height_m), center[1]]
    cam.quat = [math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0]  # looks along +y, image up = +z


def _scale_template(spec: mujoco.MjSpec, scale: float) -> None:
    for geom in spec.geoms:
        geom.pos = np.asarray(geom.pos) * scale
        geom.size = np.asarray(geom.size) * scale
    for light in spec.lights:
        light.pos = np.asarray(light.pos) * scale
    for body in spec.bodies:
        if body.name != "world":
            body.pos = np.asarray(body.pos) * scale


def build_spec(config: ChainConfig) -> mujoco.MjSpec:
    """The MjSpec of the chain described by ``config`` (not compiled)."""
    if not isinstance(config, ChainConfig):
        raise ParameterError(f"config must be a ChainConfig, got {type(config).__name__}")
    spec = mujoco.MjSpec.from_file(str(template_path()))
    length = config.chain_length_m
    _scale_template(spec, length)
    spec.option.timestep = config.timestep_s

    base = spec.body("base")
    base_pos = np.asarray(base.pos, dtype=float)
    spec.stat.extent = 2.0 * length
    spec.stat.center = base_pos

    link_len, r = config.link_length_m, config.link_radius_m
    bladder_class = spec.find_default("bladder")
    parent = base
    for i in range(config.n_links):
        body = parent.add_body(name=f"link{i}", pos=[0.0 if i == 0 else link_len, 0.0, 0.0])
        body.add_joint(name=f"joint{i}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, -1.0, 0.0],
                       damping=config.damping_nms_per_rad, armature=config.armature_kgm2)
        body.add_geom(bladder_class, name=f"bladder{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      fromto=[0.0, 0.0, 0.0, link_len, 0.0, 0.0], size=[r, 0.0, 0.0],
                      mass=config.link_mass_kg)
        parent = body
    parent.add_site(name="tip", pos=[link_len, 0.0, 0.0], size=[0.3 * r, 0.0, 0.0],
                    rgba=[1.0, 1.0, 1.0, 0.0])

    # Fixed cameras sized from the chain length alone.  "side": every pose the chain can
    # take (the disc of radius L about the base); "bend": bends toward +y, twice as large.
    _add_camera(spec, "side", base_pos, (0.0, 0.0), CAMERA_MARGIN * length)
    _add_camera(spec, "bend", base_pos, (BEND_VIEW_CENTER[0] * length,
                                         BEND_VIEW_CENTER[1] * length), BEND_VIEW_HALF * length)

    obstacle_class = spec.find_default("obstacle")
    for j, box in enumerate(config.obstacles):
        (cx, cy), (hx, hy) = box.center_m, box.half_size_m
        spec.worldbody.add_geom(obstacle_class, name=f"obstacle{j}",
                                type=mujoco.mjtGeom.mjGEOM_BOX, pos=base_pos + [cx, 0.0, cy],
                                size=[hx, 2.0 * r, hy])

    if config.mode == "dynamic":
        for i in range(config.n_links):
            act = spec.add_actuator(name=f"act{i}", target=f"joint{i}",
                                    trntype=mujoco.mjtTrn.mjTRN_JOINT)
            act.set_to_position(kp=config.kp_nm_per_rad)
    return spec


def build_model(config: ChainConfig) -> mujoco.MjModel:
    """Compile :func:`build_spec`."""
    return build_spec(config).compile()
