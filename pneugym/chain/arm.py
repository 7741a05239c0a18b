"""A planar arm of S pneumatic actuators in series: its MuJoCo model, scene and Eq. 19 pose.

Segment k (k = 0..S-1, from the base) is a chain of ``n_links`` links of length
L_k / n_links, one per bladder of its own actuator; its first link hangs from the last
link of segment k-1, so its base heading is the previous segment's tip heading (planar,
all hinges about world -y as in :mod:`pneugym.chain.builder`). Names: bodies
``seg{k}_link{i}``, hinges ``seg{k}_joint{i}``, geoms ``seg{k}_bladder{i}``, the ``tip``
site on the last link, the ``side`` and ``bend`` cameras framed for the total length
L = sum L_k (so :func:`pneugym.envs.rendering.project_to_pixels` with L works unchanged).
The scene drives the joints through :class:`~pneugym.chain.coupling.JointCoupling`:
segment k is channel k.
"""

from __future__ import annotations

import mujoco
import numpy as np

from pneugym.chain import builder as _b
from pneugym.chain.coupling import JointCoupling
from pneugym.errors import ParameterError, check_choice, check_int, check_positive
from pneugym.mechanics import DEFAULT_COMPLIANCE_RAD_PER_PA

MAX_SEGMENTS = 8


def check_segment_lengths(segment_lengths_m) -> tuple[float, ...]:
    """(L_0, ..., L_{S-1}) in m, 1 <= S <= 8, each > 0; ParameterError naming the parameter."""
    try:
        lengths = tuple(float(v) for v in segment_lengths_m)
    except (TypeError, ValueError):
        raise ParameterError(f"segment_lengths_m must be a sequence of lengths (m), got "
                             f"{segment_lengths_m!r}") from None
    if not 1 <= len(lengths) <= MAX_SEGMENTS:
        raise ParameterError(f"segment_lengths_m must hold 1..{MAX_SEGMENTS} lengths, got {len(lengths)}")
    return tuple(float(check_positive(f"segment_lengths_m[{k}]", v, "m")) for k, v in enumerate(lengths))


def joint_names(n_segments: int, n_links: int) -> dict[int, list[str]]:
    """{segment k: its hinge names, base first}: the coupling's channel map."""
    return {k: [f"seg{k}_joint{i}" for i in range(n_links)] for k in range(n_segments)}


def build_arm_spec(segment_lengths_m, n_links: int, *, timestep_s: float = _b.DEFAULT_TIMESTEP_S,
                   density_kg_m3: float = _b.DEFAULT_DENSITY_KG_M3) -> mujoco.MjSpec:
    """The MjSpec of the arm (not compiled), from the template ``models/chain.xml``.

    Link radius of segment k: 4 % of L_k; link mass: density * pi r^2 l (kg).
    """
    lengths = check_segment_lengths(segment_lengths_m)
    n = check_int("n_links", n_links, low=1)
    spec = mujoco.MjSpec.from_file(str(_b.template_path()))
    total = sum(lengths)
    _b._scale_template(spec, total)
    spec.option.timestep = check_positive("timestep_s", timestep_s, "s")
    base = spec.body("base")
    base_pos = np.asarray(base.pos, dtype=float)
    spec.stat.extent = 2.0 * total
    spec.stat.center = base_pos
    bladder = spec.find_default("bladder")
    parent, offset = base, 0.0
    for k, seg_len in enumerate(lengths):
        link, r = seg_len / n, _b.RADIUS_PER_CHAIN_LENGTH * seg_len
        mass = density_kg_m3 * np.pi * r ** 2 * link
        for i in range(n):
            body = parent.add_body(name=f"seg{k}_link{i}", pos=[offset, 0.0, 0.0])
            body.add_joint(name=f"seg{k}_joint{i}", type=mujoco.mjtJoint.mjJNT_HINGE,
                           axis=[0.0, -1.0, 0.0])
            body.add_geom(bladder, name=f"seg{k}_bladder{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                          fromto=[0.0, 0.0, 0.0, link, 0.0, 0.0], size=[r, 0.0, 0.0], mass=mass)
            parent, offset = body, link
    parent.add_site(name="tip", pos=[offset, 0.0, 0.0], size=[0.01 * total, 0.0, 0.0],
                    rgba=[1.0, 1.0, 1.0, 0.0])
    _b._add_camera(spec, "side", base_pos, (0.0, 0.0), _b.CAMERA_MARGIN * total)
    _b._add_camera(spec, "bend", base_pos, (_b.BEND_VIEW_CENTER[0] * total,
                                            _b.BEND_VIEW_CENTER[1] * total), _b.BEND_VIEW_HALF * total)
    return spec


def arm_tip_poses(p, compliance_rad_per_pa, segment_lengths_m) -> np.ndarray:
    """(M, 3) tip x, y (m, base at the origin) and heading (rad) of M arms from their
    bladder pressures ``p`` (M, S, N) in Pa: joint n of segment k turns by c_k p_kn (Eq. 19)
    relative to the previous link, the headings accumulate over the whole arm. c (rad/Pa):
    a scalar, one per segment (S,), one per arm (M, 1) or per arm and segment (M, S)."""
    p = np.asarray(p, dtype=float)
    lengths = np.asarray(segment_lengths_m, dtype=float)
    if p.ndim != 3 or p.shape[1] != lengths.size:
        raise ParameterError(f"p must have shape (M, {lengths.size}, N) (Pa), got {p.shape}")
    try:
        c = np.broadcast_to(np.asarray(compliance_rad_per_pa, dtype=float), p.shape[:2])
    except ValueError:
        raise ParameterError(f"compliance_rad_per_pa must broadcast to (arms, segments) = "
                             f"{p.shape[:2]} (rad/Pa), got shape "
                             f"{np.shape(compliance_rad_per_pa)}") from None
    heading = np.cumsum((c[:, :, None] * p).reshape(p.shape[0], -1), axis=1)
    link = np.repeat(lengths / p.shape[2], p.shape[2])
    return np.stack([(link * np.cos(heading)).sum(axis=1), (link * np.sin(heading)).sum(axis=1),
                     heading[:, -1]], axis=1)


class ArmScene:
    """The MuJoCo arm, posed from (S, N) bladder pressures through a JointCoupling.

    Parameters: ``segment_lengths_m`` (S lengths, m), ``n_links`` (bladders per segment),
    ``compliance_rad_per_pa`` (c, one or S values), ``mode`` ("kinematic" | "dynamic");
    dynamic mode's gain follows :func:`pneugym.chain.builder.default_gains` for the whole
    arm (gravity sags the tip by ~0.2 % of a mean link).
    """

    def __init__(self, segment_lengths_m, n_links: int, *,
                 compliance_rad_per_pa=DEFAULT_COMPLIANCE_RAD_PER_PA, mode: str = "kinematic"):
        self.segment_lengths_m = check_segment_lengths(segment_lengths_m)
        self.n_links = n = check_int("n_links", n_links, low=1)
        self.mode = check_choice("mode", mode, _b.MODES)
        s = len(self.segment_lengths_m)
        comp = np.broadcast_to(np.asarray(compliance_rad_per_pa, dtype=float), (s,))
        spec = build_arm_spec(self.segment_lengths_m, n)
        link = sum(self.segment_lengths_m) / (s * n)
        mass = _b.DEFAULT_DENSITY_KG_M3 * np.pi * (_b.RADIUS_PER_CHAIN_LENGTH * link * n) ** 2 * link
        kp, _, _ = _b.default_gains(s * n, link, mass)
        self.coupling = JointCoupling(spec, joint_names(s, n), mode=self.mode, kp_nm_per_rad=kp,
                                      compliance_rad_per_pa={k: float(comp[k]) for k in range(s)})
        self.model, self.data = self.coupling.model, self.coupling.data
        m = self.model
        self._base = np.array(m.body("base").pos)
        self._link_ids = np.array([m.body(f"seg{k}_link{i}").id for k in range(s) for i in range(n)])
        self._frames = None

    @property
    def n_segments(self) -> int:
        return len(self.segment_lengths_m)

    @property
    def length_m(self) -> float:
        """Total length L = sum L_k (m)."""
        return float(sum(self.segment_lengths_m))

    def set_compliance(self, compliance_rad_per_pa) -> None:
        """c of Eq. 19 (rad/Pa), one value or S (segment k = channel k), for the next poses."""
        comp = np.asarray(compliance_rad_per_pa, dtype=float).reshape(-1)
        if comp.size not in (1, self.n_segments):
            raise ParameterError(f"compliance_rad_per_pa must be one value or {self.n_segments} "
                                 f"(rad/Pa), got {comp.size}")
        comp = np.broadcast_to(comp, (self.n_segments,))
        self.coupling.set_compliance({k: float(comp[k]) for k in range(self.n_segments)})

    def set_pose(self, p) -> None:
        """The pose of (S, N) bladder pressures (Pa), at rest."""
        self.coupling.set_pose(self._p(p))

    def follow(self, p, duration_s: float) -> None:
        """Move toward the pose of (S, N) pressures for ``duration_s`` (kinematic: jump)."""
        self.coupling.set_pressures(self._p(p))
        self.coupling.advance(duration_s)

    def reset(self) -> None:
        self.coupling.reset()

    def _p(self, p) -> np.ndarray:
        arr = np.asarray(p, dtype=float)
        if arr.shape != (self.n_segments, self.n_links):
            raise ParameterError(f"p must have shape ({self.n_segments}, {self.n_links}) (Pa), "
                                 f"got {arr.shape}")
        return arr

    def tip_pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, heading_rad) of the ``tip`` site relative to the base."""
        tip = self.data.site("tip").xpos
        return (float(tip[0] - self._base[0]), float(tip[2] - self._base[2]),
                float(self.coupling.qpos().sum()))

    def link_points(self) -> np.ndarray:
        """Base, joints and tip in the arm plane (m), shape (S N + 1, 2)."""
        pts = np.vstack([self.data.xpos[self._link_ids], self.data.site("tip").xpos[None, :]])
        return np.column_stack([pts[:, 0] - self._base[0], pts[:, 2] - self._base[2]])

    def set_pressure_colors(self, p, p_max: float) -> None:
        """Colour every link by its bladder pressure (viridis, 0 to ``p_max`` Pa)."""
        self.coupling.set_pressure_colors(self._p(p), p_max)

    def get_state(self) -> dict:
        """MuJoCo's integration state and the targets (dynamic mode's memory)."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return {"mujoco_integration": state, "targets": self.coupling.targets}

    def set_state(self, state: dict) -> None:
        mujoco.mj_setState(self.model, self.data, np.asarray(state["mujoco_integration"]),
                           mujoco.mjtState.mjSTATE_INTEGRATION)
        self.coupling.set_targets(state["targets"])
        mujoco.mj_forward(self.model, self.data)

    @property
    def has_renderer(self) -> bool:
        return self._frames is not None and self._frames.created

    def render(self, width: int = 320, height: int = 240, camera: str = "bend") -> np.ndarray:
        """uint8 RGB frame (height, width, 3) from a named camera ("bend" or "side")."""
        if self._frames is None:
            from pneugym.chain.render import LazyRenderer
            self._frames = LazyRenderer(self.model)
        return self._frames.render(self.data, width, height, camera)

    def close(self) -> None:
        frames, self._frames = self._frames, None
        if frames is not None:
            frames.close()
