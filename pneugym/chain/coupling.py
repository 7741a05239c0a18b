"""Couple pneugym channels to named joints of your own MuJoCo model (MJCF).

Each coupled channel drives one joint per bladder, listed from the inlet: by Eq. 19 the
joint of bladder n turns by c * p_n relative to its parent, so in a chain of nested hinges
(each joint's body a child of the previous one) the link headings are the cumulative sums
and the chain bends exactly like pneugym's own (:mod:`pneugym.mechanics`). A positive
pressure turns a joint positively about its own axis (``axis`` in the MJCF).

* ``mode="kinematic"``: :meth:`JointCoupling.step` writes the angles into ``qpos`` (their
  velocities zero) and runs ``mj_forward``; the rest of the model is not integrated.
* ``mode="dynamic"``: one position actuator per coupled joint (``pneugym_ch{c}_j{n}``,
  gain ``kp_nm_per_rad``) is added to the model, and each coupled joint gets the armature
  kp / w0^2 and the damping 2 kp / w0 (w0 = 40 rad/s, critical damping: the joint follows
  its target on a ~25 ms time scale whatever the size of your links, as pneugym's own
  chain does; pass ``armature_kgm2``/``damping_nms_per_rad`` to choose others);
  :meth:`JointCoupling.step` sets their targets and integrates with ``mj_step``, so
  inertia, gravity and contact act.

Example (see docs/own_mjcf.md)::

    coupling = JointCoupling("my_robot.xml", {0: ["j1", "j2", "j3"]}, mode="dynamic")
    stepper = FluidStepper(BladderActuator(n_bladders=3).grid())
    stepper.set_inlet("pressure", pressure=1e5)
    for _ in range(100):
        stepper.advance(0.01)
        coupling.step(stepper, 0.01)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import mujoco
import numpy as np

from pneugym.chain.builder import DAMPING_RATIO, MODES, NATURAL_FREQUENCY_RAD_S
from pneugym.chain.colormap import pressure_rgb
from pneugym.errors import ParameterError, check_choice, check_finite, check_nonnegative, check_positive
from pneugym.mechanics import DEFAULT_COMPLIANCE_RAD_PER_PA

#: Joint types a bladder can drive (a slide joint takes c * p in metres: c in m/Pa).
COUPLABLE_JOINTS = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
_COUPLABLE = {int(t) for t in COUPLABLE_JOINTS}
DEFAULT_KP_NM_PER_RAD = 1.0
_STEP_TOLERANCE = 1e-6


def load_spec(mjcf) -> mujoco.MjSpec:
    """An MjSpec from an MJCF path, an XML string (it starts with ``<``) or an MjSpec (copied)."""
    if isinstance(mjcf, mujoco.MjSpec):
        return mjcf.copy()
    if isinstance(mjcf, Path) or (isinstance(mjcf, str) and not mjcf.lstrip().startswith("<")):
        path = Path(mjcf)
        if not path.is_file():
            raise ParameterError(f"mjcf must be an MJCF file, an XML string or an MjSpec; no file {path}")
        return mujoco.MjSpec.from_file(str(path))
    if isinstance(mjcf, str):
        try:
            return mujoco.MjSpec.from_string(mjcf)
        except Exception as exc:
            raise ParameterError(f"mjcf: MuJoCo could not parse the XML string ({exc})") from None
    raise ParameterError(f"mjcf must be an MJCF path, an XML string or an MjSpec, got {type(mjcf).__name__}")


def _check_channels(channels) -> dict[int, tuple[str, ...]]:
    if not isinstance(channels, Mapping) or not channels:
        raise ParameterError(f"channels must be a non-empty mapping {{channel index: [joint names, "
                             f"one per bladder from the inlet]}}, got {channels!r}")
    out, seen = {}, set()
    for key, names in channels.items():
        if isinstance(key, bool) or not isinstance(key, (int, np.integer)) or key < 0:
            raise ParameterError(f"channels: keys must be channel indices (integers >= 0), got {key!r}")
        if isinstance(names, str) or not isinstance(names, Sequence) or not names:
            raise ParameterError(f"channels[{key}] must be a non-empty list of joint names, got {names!r}")
        for name in names:
            if not isinstance(name, str):
                raise ParameterError(f"channels[{key}]: joint names must be strings, got {name!r}")
            if name in seen:
                raise ParameterError(f"channels: joint {name!r} is coupled twice")
            seen.add(name)
        out[int(key)] = tuple(names)
    return out


class JointCoupling:
    """A user's MuJoCo model whose named joints follow pneugym bladder pressures.

    Parameters
    ----------
    mjcf : path, XML string or mujoco.MjSpec
        The model; it is compiled here (with actuators added in dynamic mode).
    channels : {int: [str, ...]}
        Channel index (row of the stepper's batch) -> joint names, one per bladder, inlet first.
    compliance_rad_per_pa : float > 0 or {int: float}
        c of Eq. 19 (rad/Pa) for every channel, or per channel; default 3 deg/bar.
    mode : "kinematic" | "dynamic"
        See the module docstring.
    kp_nm_per_rad : float > 0
        Dynamic mode: stiffness of each added position actuator (N m/rad); default 1.
    armature_kgm2, damping_nms_per_rad : float >= 0 or None
        Dynamic mode: set on each coupled joint (None: from kp, see the module docstring).
    """

    def __init__(self, mjcf, channels, *, compliance_rad_per_pa=DEFAULT_COMPLIANCE_RAD_PER_PA,
                 mode: str = "kinematic", kp_nm_per_rad: float = DEFAULT_KP_NM_PER_RAD,
                 armature_kgm2: float | None = None, damping_nms_per_rad: float | None = None):
        self.mode = check_choice("mode", mode, MODES)
        self.channels = _check_channels(channels)
        if isinstance(compliance_rad_per_pa, Mapping):
            missing = sorted(set(self.channels) - set(compliance_rad_per_pa))
            if missing:
                raise ParameterError(f"compliance_rad_per_pa has no value for channels {missing}")
            comp = {k: compliance_rad_per_pa[k] for k in self.channels}
        else:
            comp = dict.fromkeys(self.channels, compliance_rad_per_pa)
        self.compliance = {k: float(check_positive(f"compliance_rad_per_pa[{k}]", v, "rad/Pa"))
                           for k, v in comp.items()}
        self.kp_nm_per_rad = kp = float(check_positive("kp_nm_per_rad", kp_nm_per_rad, "N m/rad"))
        armature = (kp / NATURAL_FREQUENCY_RAD_S ** 2 if armature_kgm2 is None
                    else float(check_nonnegative("armature_kgm2", armature_kgm2, "kg m^2")))
        damping = (2 * DAMPING_RATIO * kp / NATURAL_FREQUENCY_RAD_S if damping_nms_per_rad is None
                   else float(check_nonnegative("damping_nms_per_rad", damping_nms_per_rad, "N m s/rad")))
        self.spec = spec = load_spec(mjcf)
        names = {j.name for j in spec.joints}
        for k, joints in self.channels.items():
            for name in joints:
                if name not in names:
                    raise ParameterError(f"channels[{k}]: the model has no joint {name!r} "
                                         f"(its joints: {sorted(n for n in names if n)})")
        if self.mode == "dynamic":
            for k, joints in self.channels.items():
                for n, name in enumerate(joints):
                    joint = spec.joint(name)
                    joint.armature = armature
                    joint.damping = [damping, 0.0, 0.0]  # (linear, then higher-order terms)
                    act = spec.add_actuator(name=f"pneugym_ch{k}_j{n}", target=name,
                                            trntype=mujoco.mjtTrn.mjTRN_JOINT)
                    act.set_to_position(kp=self.kp_nm_per_rad)
        try:
            self.model = spec.compile()
        except Exception as exc:
            raise ParameterError(f"mjcf: the model does not compile ({exc})") from None
        self.data = mujoco.MjData(self.model)
        m = self.model
        flat = [name for joints in self.channels.values() for name in joints]
        for name in flat:
            if int(m.joint(name).type[0]) not in _COUPLABLE:
                raise ParameterError(f"channels: joint {name!r} must be a hinge or a slide joint")
        self._qadr = np.array([m.joint(name).qposadr[0] for name in flat])
        self._dadr = np.array([m.joint(name).dofadr[0] for name in flat])
        self._act = (np.array([m.actuator(f"pneugym_ch{k}_j{n}").id
                               for k, joints in self.channels.items() for n in range(len(joints))])
                     if self.mode == "dynamic" else None)
        self._scale = np.array([self.compliance[k] for k, joints in self.channels.items()
                                for _ in joints])
        self._geoms = [[g for g in range(m.ngeom) if m.geom_bodyid[g] == m.jnt_bodyid[m.joint(name).id]]
                       for name in flat]
        self._targets = np.zeros(len(flat))
        mujoco.mj_forward(m, self.data)

    # -- pressures -> joints ---------------------------------------------------------------
    def set_compliance(self, compliance_rad_per_pa) -> None:
        """Change c of Eq. 19 (rad/Pa): one value for every channel or {channel: value}
        (e.g. an episode's randomised compliance); the next targets use it."""
        if isinstance(compliance_rad_per_pa, Mapping):
            unknown = sorted(set(compliance_rad_per_pa) - set(self.channels))
            if unknown:
                raise ParameterError(f"compliance_rad_per_pa: no channels {unknown} in this coupling")
            comp = {**self.compliance, **compliance_rad_per_pa}
        else:
            comp = dict.fromkeys(self.channels, compliance_rad_per_pa)
        self.compliance = {k: float(check_positive(f"compliance_rad_per_pa[{k}]", v, "rad/Pa"))
                           for k, v in comp.items()}
        self._scale = np.array([self.compliance[k] for k, joints in self.channels.items()
                                for _ in joints])

    @property
    def n_joints(self) -> int:
        return len(self._targets)

    def _rows(self, bladder_p) -> np.ndarray:
        """Bladder pressures (Pa) -> the coupled joints' pressures in order: a (B, N) array
        (a stepper's ``probe_pressure()``) or a list of B rows, one per channel (channels of
        different bladder counts, from different steppers)."""
        if isinstance(bladder_p, (list, tuple)):
            rows = [np.asarray(check_finite(f"bladder_p[{k}]", r), dtype=float).reshape(-1)
                    for k, r in enumerate(bladder_p)]
        else:
            p = np.asarray(check_finite("bladder_p", bladder_p), dtype=float)
            if p.ndim != 2:
                raise ParameterError(f"bladder_p must have shape (channels, bladders) in Pa or "
                                     f"be a list of rows, got shape {p.shape}")
            rows = list(p)
        parts = []
        for k, joints in self.channels.items():
            if k >= len(rows) or rows[k].shape != (len(joints),):
                got = "no row" if k >= len(rows) else f"{rows[k].size} pressures"
                raise ParameterError(f"bladder_p does not fit channel {k} with {len(joints)} "
                                     f"joints (one per bladder): {got}")
            parts.append(rows[k])
        return np.concatenate(parts)

    def joint_angles(self, bladder_p) -> np.ndarray:
        """Relative joint targets c * p_n (rad) of every coupled joint, channels in order."""
        return self._scale * self._rows(bladder_p)

    def set_pressures(self, bladder_p) -> None:
        """Set the targets from (B, N) bladder pressures (Pa): the next :meth:`advance` goes there."""
        self.set_targets(self.joint_angles(bladder_p))

    def set_targets(self, angles) -> None:
        """Set the coupled joints' targets directly (rad, channels in order)."""
        arr = np.asarray(check_finite("angles", angles), dtype=float)
        if arr.shape != self._targets.shape:
            raise ParameterError(f"angles must have shape {self._targets.shape} (rad), got {arr.shape}")
        self._targets[:] = arr
        if self._act is not None:
            self.data.ctrl[self._act] = self._targets

    def advance(self, duration_s: float = 0.0) -> None:
        """Kinematic: the joints jump to the targets (``mj_forward``); dynamic: ``mj_step``
        for ``duration_s`` (a multiple of the model's timestep)."""
        m, d = self.model, self.data
        duration_s = check_nonnegative("duration_s", duration_s, "s")
        if self._act is None:
            d.time += duration_s
            d.qpos[self._qadr] = self._targets
            d.qvel[self._dadr] = 0.0
            mujoco.mj_forward(m, d)
            return
        dt = float(m.opt.timestep)
        n = round(duration_s / dt)
        if abs(n * dt - duration_s) > _STEP_TOLERANCE * dt:
            raise ParameterError(f"duration_s must be a multiple of the model timestep {dt:g} s, "
                                 f"got {duration_s:g} s")
        if n:
            mujoco.mj_step(m, d, nstep=n)
        mujoco.mj_forward(m, d)

    def step(self, stepper, duration_s: float = 0.0) -> None:
        """Follow a :class:`~pneugym.fluid.FluidStepper`'s bladder pressures for ``duration_s``."""
        self.set_pressures(stepper.probe_pressure())
        self.advance(duration_s)

    def set_pose(self, bladder_p) -> None:
        """Put the coupled joints at the angles of ``bladder_p`` at rest (either mode)."""
        self.set_pressures(bladder_p)
        self.data.qpos[self._qadr] = self._targets
        self.data.qvel[self._dadr] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def qpos(self) -> np.ndarray:
        """Actual positions of the coupled joints (rad), channels in order."""
        return self.data.qpos[self._qadr].copy()

    @property
    def targets(self) -> np.ndarray:
        return self._targets.copy()

    def reset(self) -> None:
        """The model's reference pose at rest, time 0, targets 0."""
        mujoco.mj_resetData(self.model, self.data)
        self._targets[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def set_pressure_colors(self, bladder_p, p_max: float) -> None:
        """Colour the geoms of each coupled joint's body by its bladder pressure (viridis,
        0 to ``p_max`` Pa)."""
        rgb = pressure_rgb(self._rows(bladder_p), p_max)
        for geoms, colour in zip(self._geoms, rgb):
            if geoms:
                self.model.geom_rgba[geoms, :3] = colour
                self.model.geom_rgba[geoms, 3] = 1.0
                self.model.geom_matid[geoms] = -1  # a material would override geom_rgba
