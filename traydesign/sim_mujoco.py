"""A second physics engine: the tray, its ropes and the object as a MuJoCo contact model.

:func:`simulate_mujoco` runs any controller of the protocol in
:mod:`traydesign.controllers.base` (``reset()``, ``__call__(t, obs) -> u``, the pivot
acceleration in the world frame) on a MuJoCo model built from a :class:`~traydesign.params.TraySystem`
by :func:`model_xml`.  Unlike :func:`traydesign.sim.simulate`, which holds the object rigidly and
reports the friction margin ``s*``, MuJoCo lets the object slide and tip: the result records the
object's displacement relative to the tray (position in the tray's plane and yaw), the tray's
swing and the rope tensions.

The model
---------
- **Pivot and base motion.**  The pivot is driven kinematically by writing the model in the
  pivot's frame: that frame translates (only the base moves) with the prescribed acceleration
  ``u``, so every body feels the uniform inertial acceleration ``-u`` on top of gravity, and the
  engine sets MuJoCo's gravity to ``g - u`` for each control step.  This is exact for a
  translating frame (contact, friction and the ropes depend only on relative motion; the model
  has no air drag) and avoids MuJoCo's mocap bodies, which carry zero velocity: a tray geom on a
  mocap body that moves at 1 m/s would look at rest to the friction solver, and a rope attached to
  one trails it.  World-frame quantities are the pivot-frame ones plus the pivot's own trajectory,
  which the engine integrates exactly (``u`` is held over each control step).
- **Ropes.**  ``n_ropes`` spatial tendons from the anchors on the tray rim to a site at the
  pivot, each ``limited`` to ``[0, l_rope]`` with ``l_rope`` the anchor-pivot distance at rest:
  a taut rope pulls, a slack rope does nothing.  They are the only suspension.  With MuJoCo's
  default soft limit (time constant 20 ms, impedance 0.9-0.95) the ropes stretch: the tray hangs
  0.73 mm low and its period is 0.12 % long; :data:`ROPE_SOLREF` (time constant 2 ms, critically
  damped) and :data:`ROPE_SOLIMP` (impedance 0.99) cut that to 1 um and 0.006 %.  With
  the pivot fixed in its own frame the tendons need no other support (no connect equality); the
  tray does not bounce on them.  Rope tension is the tendon limit's constraint force.
- **Tray.**  A free body with the disk's inertia from :attr:`TraySystem.tray_body`; its collision
  geometry is a thin box of half side ``radius`` whose top is the tray surface (the object never
  reaches beyond the disk: :func:`traydesign.params.validate`).  On the static tray the same
  geometry is fixed to the pivot frame.
- **Object.**  A free body with the box's or cylinder's mass and inertia
  (:attr:`TraySystem.object_body`) touching the tray through small spheres
  (:data:`CONTACT_SPHERE_RADIUS`) at the system's contact points (box corners, cylinder rim), the
  same points as the friction-margin model.  Sphere-box contacts are exact in MuJoCo, where
  flat cylinder-on-box contacts would give one point and rock.
- **Contacts.**  ``condim = 3`` (sliding friction only, no torsional or rolling friction, as in
  the point-contact model), friction ``mu`` on both geoms (MuJoCo takes the larger),
  elliptic cones, ``impratio`` :data:`IMPRATIO` (friction as stiff as the normal direction, so a
  feasible object does not creep through constraint softness).  No no-slip iterations
  (:data:`NOSLIP_ITERATIONS`): at the step below 20 of them changed the slip of sliding objects by
  less than 0.5 % and the creep of a feasible one by 3 % (0.67 vs 0.65 um), and cost 40 % of the
  run time.
- **Timestep and contact stiffness.**  :data:`TIMESTEP` 0.25 ms, contact time constant 4 ms
  (:data:`CONTACT_SOLREF`, critically damped), semi-implicit Euler, Newton solver.  The slip near
  the sliding boundary is what the step must resolve: at a step of half the time constant (MuJoCo's
  lower limit) pairs of contact spheres drop out of contact for single steps while the object
  slides, and the slip depends on the step.  Measured on the paper preset (hanging tray, a = 3
  m/s^2, no stabilizer, s_min = -3.0 mN): with a 2 ms time constant 0.89 / 0.36 / 0.18 / 0.11 /
  0.084 mm at 1 / 0.5 / 0.25 / 0.125 / 0.0625 ms; with 4 ms 0.41 / 0.13 / 0.094 / 0.073 / 0.063
  mm; with 8 ms 0.058 / 0.059 / 0.059 / 0.060 mm from 1 ms down.  A Coulomb block driven by the
  rigid model's own contact forces slides 0.071 mm.  The softer 8 ms contact converges at 1 ms
  but its spring (about 20 Hz) sits inside the base-vibration band (5-30 Hz) and raises the
  hanging-tray slip under vibration by up to 45 % over the stiffer contacts, where 2 ms and 4 ms
  agree.  4 ms (about 40 Hz, above the band) at 0.25 ms: the slip at the step and at half of it
  agree within 20 % or 0.05 mm (``traydesign validate mujoco`` checks that on its sliding points),
  where the 2 ms contact needs 0.125 ms, twice the cost.  The controller runs every ``dt`` (a multiple of the timestep) with its output held;
  :class:`Numerics` sets other values.
- **Start.**  Ropes and contacts settle for :data:`SETTLE_S` of simulated time under gravity
  alone before ``t = 0``; displacements are measured from the settled place.

Frames: world z up, ``g = [0, 0, -9.81]``; the tray frame is the tray body's (aligned with the
world at rest, origin at the pivot), as :mod:`traydesign.sim`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from . import __version__
from .controllers.base import Controller, Observation
from .params import G_WORLD, RigidBody, TraySystem, to_dict

MODES = ("hanging", "static")
TIMESTEP = 2.5e-4  #: s, MuJoCo step (slip converged: see the module docstring)
ROPE_SOLREF = (2e-3, 1.0)  #: rope limit (time constant s, damping ratio)
ROPE_SOLIMP = (0.99, 0.999, 0.001)  #: rope limit impedance (d0, dwidth, width m)
CONTACT_SOLREF = (4e-3, 1.0)  #: object-tray contact (time constant s, damping ratio)
CONTACT_SOLIMP = (0.99, 0.999, 0.001)


@dataclass(frozen=True)
class Numerics:
    """MuJoCo's step and the constraints' reference time constants.

    Attributes
    ----------
    timestep : float
        s, the MuJoCo step (semi-implicit Euler).
    contact_solref, rope_solref : (float, float)
        ``(time constant s, damping ratio)`` of the object-tray contacts and of the rope limits.
        MuJoCo needs a time constant of at least two steps (it raises a smaller one to that).
    """

    timestep: float = TIMESTEP
    contact_solref: tuple[float, float] = CONTACT_SOLREF
    rope_solref: tuple[float, float] = ROPE_SOLREF

    def __post_init__(self):
        if not (isinstance(self.timestep, (int, float)) and 0 < self.timestep <= 0.01):
            raise ValueError(f"timestep: must be in (0, 0.01] s, got {self.timestep!r}")
        for name in ("contact_solref", "rope_solref"):
            tc, zeta = getattr(self, name)
            if not (tc >= 2 * self.timestep * (1 - 1e-9) and zeta > 0):
                raise ValueError(f"{name}: time constant must be at least two timesteps "
                                 f"({2 * self.timestep:g} s) and the damping ratio positive, got {(tc, zeta)}")

    def halved(self) -> "Numerics":
        """The same constraints at half the step: the convergence check of a slip figure."""
        return Numerics(self.timestep / 2, self.contact_solref, self.rope_solref)


NUMERICS = Numerics()  #: the engine's default numerics
CONTACT_SPHERE_RADIUS = 1e-3  #: m, the object's contact spheres
IMPRATIO = 10.0
NOSLIP_ITERATIONS = 0
SETTLE_S = 0.5  #: s of gravity-only settling before t = 0
CREEP_TOLERANCE = 1e-3  #: m, object displacement counted as "stayed put"
CONVERGENCE_REL = 0.20  #: slip at the step vs half of it: relative agreement that counts as converged
CONVERGENCE_ABS_M = 5e-5  #: m, ... or absolute agreement (0.05 mm)
MAX_STEPS = 2_000_000  #: upper limit of MuJoCo steps per run (duration / TIMESTEP)


def _inertial(body: RigidBody) -> str:
    c, I = body.c, np.array(body.inertia_com)
    return (f'mass="{body.mass:.10g}" pos="{c[0]:.10g} {c[1]:.10g} {c[2]:.10g}" '
            f'fullinertia="{I[0, 0]:.10g} {I[1, 1]:.10g} {I[2, 2]:.10g} {I[0, 1]:.10g} {I[0, 2]:.10g} {I[1, 2]:.10g}"')


def _pair(v) -> str:
    return " ".join(f"{x:.10g}" for x in v)


def model_xml(system: TraySystem, mode: str = "hanging", numerics: Numerics | None = None) -> str:
    """The MJCF text of ``system`` in ``mode`` (``'hanging'`` or ``'static'``) with ``numerics``
    (default :data:`NUMERICS`); see the module docstring.  Bodies: ``tray`` (hanging only),
    ``object``; tendons ``rope0..``."""
    if mode not in MODES:
        raise ValueError(f"mode: unknown mode {mode!r} for the MuJoCo engine (choose from {', '.join(MODES)})")
    num = NUMERICS if numerics is None else numerics
    L, R, th, mu = system.length, system.tray.radius, system.tray.thickness, system.mu
    sr = CONTACT_SPHERE_RADIUS
    contact = (f'condim="3" friction="{mu:.10g} 0 0" solref="{_pair(num.contact_solref)}" '
               f'solimp="{_pair(CONTACT_SOLIMP)}"')
    tray_geom = f'<geom name="tray_top" type="box" size="{R:.10g} {R:.10g} {th / 2:.10g}" pos="0 0 {-L - th / 2:.10g}" {contact} mass="0"/>'
    spheres = "\n      ".join(
        f'<geom name="foot{i}" type="sphere" size="{sr}" pos="{p[0]:.10g} {p[1]:.10g} {p[2] + sr:.10g}" {contact} mass="0"/>'
        for i, p in enumerate(system.contact_points_body))
    obj = (f'<body name="object"><freejoint/><inertial {_inertial(system.object_body)}/>\n      {spheres}\n    </body>')
    if mode == "static":
        tray = f"<body name=\"tray\">{tray_geom}</body>"  # no joint: fixed to the pivot frame
        tendons = ""
    else:
        anchors = system.anchor_points_body
        sites = "".join(f'<site name="anchor{i}" pos="{a[0]:.10g} {a[1]:.10g} {a[2]:.10g}"/>' for i, a in enumerate(anchors))
        tray = (f'<body name="tray"><freejoint/><inertial {_inertial(system.tray_body)}/>{tray_geom}{sites}</body>')
        lim = f'solreflimit="{_pair(num.rope_solref)}" solimplimit="{_pair(ROPE_SOLIMP)}"'
        tendons = "\n    ".join(
            f'<spatial name="rope{i}" limited="true" range="0 {np.linalg.norm(a):.10g}" {lim}>'
            f'<site site="pivot"/><site site="anchor{i}"/></spatial>' for i, a in enumerate(anchors))
    return f"""<mujoco model="traydesign-{system.name}-{mode}">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{num.timestep!r}" integrator="Euler" solver="Newton" cone="elliptic" impratio="{IMPRATIO}"
          noslip_iterations="{NOSLIP_ITERATIONS}" gravity="{_pair(G_WORLD)}"/>
  <worldbody>
    <site name="pivot" pos="0 0 0"/>
    {tray}
    {obj}
  </worldbody>
  <tendon>
    {tendons}
  </tendon>
</mujoco>
"""


def slip_converged(slip_m: float, slip_half_m: float, rel: float = CONVERGENCE_REL,
                   abs_m: float = CONVERGENCE_ABS_M) -> bool:
    """Whether a slip figure at the step (``slip_m``, m) and at half of it (``slip_half_m``)
    agree within ``rel`` of the finer one or within ``abs_m`` (m)."""
    diff = abs(slip_m - slip_half_m)
    return bool(diff <= abs_m or diff <= rel * abs(slip_half_m))


def creep_bound(system: TraySystem, numerics: Numerics | None = None) -> float:
    """Scale of the soft contact's elastic creep, m: the deflection ``mu g (tau zeta)^2`` of a
    constraint with reference time constant ``tau`` and damping ratio ``zeta`` (stiffness
    ``1/(tau zeta)^2`` per unit mass) under the full friction load ``mu g`` per unit mass.  A feasible object displaced by more than
    this has slid."""
    tau, zeta = (NUMERICS if numerics is None else numerics).contact_solref
    return float(system.mu * np.linalg.norm(G_WORLD) * (tau * zeta) ** 2)


# --------------------------------------------------------------------------- result
def tilt_angle(C: np.ndarray) -> np.ndarray:
    """Swing angle (rad) of orientations ``C`` (..., 3, 3): the tray normal's angle from world z."""
    return np.arccos(np.clip(np.asarray(C)[..., 2, 2], -1.0, 1.0))


@dataclass
class MujocoResult:
    """Time series of a MuJoCo run, one row per control step (``N`` rows), world frame unless
    said: ``t`` (N,) s; ``u`` (N, 3) pivot acceleration; ``r``/``r_dot`` (N, 3) pivot;
    ``r_tray``/``v_tray`` (N, 3) tray CoM; ``C`` (N, 3, 3) tray orientation (world from tray);
    ``omega`` (N, 3) tray angular velocity, tray frame, rad/s; ``obj_disp`` (N, 3) the object's
    displacement from its settled place, tray frame, m; ``obj_yaw`` (N,) its rotation about the
    tray normal, rad; ``tensions`` (N, n_ropes) N (empty for the static tray)."""

    t: np.ndarray
    u: np.ndarray
    r: np.ndarray
    r_dot: np.ndarray
    r_tray: np.ndarray
    v_tray: np.ndarray
    C: np.ndarray
    omega: np.ndarray
    obj_disp: np.ndarray
    obj_yaw: np.ndarray
    tensions: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def slip(self) -> np.ndarray:
        """Distance of the object from its initial place in the tray's plane, (N,), m."""
        return np.linalg.norm(self.obj_disp[:, :2], axis=1)

    @property
    def slip_max_m(self) -> float:
        return float(np.max(self.slip)) if len(self.t) else 0.0

    @property
    def yaw_max_rad(self) -> float:
        return float(np.max(np.abs(self.obj_yaw))) if len(self.t) else 0.0

    @property
    def swing(self) -> np.ndarray:
        """Swing angle of the tray, (N,), rad."""
        return tilt_angle(self.C)

    @property
    def swing_deg_max(self) -> float:
        return float(np.degrees(np.max(self.swing))) if len(self.t) else 0.0

    def settling_time(self, t_from: float, threshold: float = 0.01) -> float | None:
        """As :meth:`traydesign.sim.SimResult.settling_time` (tray CoM speed relative to the pivot)."""
        from .sim import settling_time

        return settling_time(self.t, np.linalg.norm(self.v_tray - self.r_dot, axis=1), t_from, threshold)

    def pivot_error_final(self, target_world) -> float | None:
        """Horizontal distance of the last pivot position from ``target_world`` (m)."""
        if target_world is None or not len(self.t):
            return None
        return float(np.linalg.norm((self.r[-1] - np.asarray(target_world, dtype=float))[:2]))

    ARRAYS = ("t", "u", "r", "r_dot", "r_tray", "v_tray", "C", "omega", "obj_disp", "obj_yaw", "tensions")

    def save(self, path) -> None:
        """npz of the series with the metadata as embedded JSON (as :meth:`SimResult.save`)."""
        import json
        from pathlib import Path

        from .io import atomic_savez, jsonable

        arrays = {k: getattr(self, k) for k in self.ARRAYS}
        arrays["meta_json"] = np.array(json.dumps(jsonable(self.meta)))
        atomic_savez(Path(path), **arrays)

    @classmethod
    def load(cls, path) -> "MujocoResult":
        import json
        from pathlib import Path

        with np.load(Path(path), allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        return cls(**{k: data[k] for k in cls.ARRAYS}, meta=json.loads(str(data["meta_json"])))

    def summary(self) -> dict[str, Any]:
        return {"object_slip_max_m": self.slip_max_m, "object_yaw_max_rad": self.yaw_max_rad,
                "swing_deg_max": self.swing_deg_max, "tray_speed_final": float(np.linalg.norm(self.v_tray[-1])),
                "steps": int(len(self.t)), "wall_s": self.meta.get("wall_s")}


# --------------------------------------------------------------------------- engine
class MujocoPlant:
    """The compiled MuJoCo model of one system and mode, with its data and the ids it reads."""

    def __init__(self, system: TraySystem, mode: str = "hanging", numerics: Numerics | None = None):
        import mujoco

        self._mj = mujoco
        self.system, self.mode = system, mode
        self.numerics = NUMERICS if numerics is None else numerics
        self.xml = model_xml(system, mode, self.numerics)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        body = lambda n: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
        self.tray_id, self.obj_id = body("tray"), body("object")
        self.hanging = mode == "hanging"
        self.n_ropes = system.n_ropes if self.hanging else 0
        self._limit_tendon = int(mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON)
        self._vel = np.zeros(6)

    def reset(self, initial_rotvec: np.ndarray | None = None, initial_omega_body: np.ndarray | None = None,
              rest_rotvec: np.ndarray | None = None) -> None:
        """Settle for :data:`SETTLE_S` under gravity, then (hanging tray) turn tray and object
        rigidly about the pivot by ``initial_rotvec`` and give both ``initial_omega_body``.
        ``rest_rotvec`` (hanging tray): the orientation the two settle in (default level), the
        hanging equilibrium of an offset object, where the settling does not start a swing."""
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        m.opt.gravity[:] = G_WORLD
        if self.hanging and rest_rotvec is not None:
            self._turn(rest_rotvec, None)
        mj.mj_step(m, d, nstep=int(round(SETTLE_S / self.numerics.timestep)))
        d.qvel[:] = 0.0
        if self.hanging and (initial_rotvec is not None or initial_omega_body is not None):
            self._turn(initial_rotvec, initial_omega_body)
        d.time = 0.0
        mj.mj_forward(m, d)
        self._p0, self._R0 = self._object_in_tray()

    def _turn(self, rotvec: np.ndarray | None, omega_body: np.ndarray | None) -> None:
        """Turn tray and object rigidly about the pivot by ``rotvec`` (rad) and set both to the
        angular velocity ``omega_body`` (tray frame after the turn, rad/s; ``None``: zero)."""
        from .sim import so3_exp

        mj, d = self._mj, self.data
        Rm = so3_exp(np.zeros(3) if rotvec is None else np.asarray(rotvec, float))
        w_world = Rm @ (np.zeros(3) if omega_body is None else np.asarray(omega_body, float))
        qrot = np.zeros(4)
        mj.mju_mat2Quat(qrot, Rm.ravel())
        for j in range(2):  # two free joints: tray, object (7 qpos, 6 qvel each)
            q = d.qpos[7 * j: 7 * j + 7]
            p = Rm @ q[:3]
            qn = np.zeros(4)
            mj.mju_mulQuat(qn, qrot, q[3:7].copy())
            q[:3], q[3:7] = p, qn
            Rb = np.zeros(9)
            mj.mju_quat2Mat(Rb, qn)
            d.qvel[6 * j: 6 * j + 3] = np.cross(w_world, p)  # velocity of the body origin
            d.qvel[6 * j + 3: 6 * j + 6] = Rb.reshape(3, 3).T @ w_world  # free joint: local frame

    def _tray_pose(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        return d.xpos[self.tray_id].copy(), d.xmat[self.tray_id].reshape(3, 3).copy()

    def _object_in_tray(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        p_t, C = self._tray_pose()
        Ro = d.xmat[self.obj_id].reshape(3, 3)
        return C.T @ (d.xpos[self.obj_id] - p_t), C.T @ Ro

    def step(self, u_world: np.ndarray, n_sub: int) -> None:
        """``n_sub`` MuJoCo steps with the pivot acceleration ``u_world`` held."""
        mj, m, d = self._mj, self.model, self.data
        m.opt.gravity[:] = G_WORLD - u_world
        mj.mj_step(m, d, nstep=n_sub)

    def read(self) -> dict[str, np.ndarray]:
        """The state in the pivot frame: tray CoM position/velocity, orientation, body angular
        velocity, object displacement and yaw in the tray frame, rope tensions (the constraint
        forces of the last MuJoCo step)."""
        mj, m, d = self._mj, self.model, self.data
        # mj_step leaves poses and velocities of the state before its integration: bring them to
        # the current qpos/qvel (kinematics only; the dynamics are untouched)
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        mj.mj_comVel(m, d)
        _, C = self._tray_pose()
        out = {"C": C}
        if self.hanging:
            mj.mj_objectVelocity(m, d, mj.mjtObj.mjOBJ_BODY, self.tray_id, self._vel, 0)
            out["p_tray"] = d.xipos[self.tray_id].copy()
            out["v_tray"] = self._vel[3:].copy()
            out["omega"] = d.qvel[3:6].copy()  # the tray's free joint: angular velocity, local frame
        else:  # fixed to the pivot frame: the tray disk's CoM, at rest
            out["p_tray"] = self.system.tray_body.c
            out["v_tray"] = np.zeros(3)
            out["omega"] = np.zeros(3)
        p, Rrel = self._object_in_tray()
        out["obj_disp"] = p - self._p0
        dR = self._R0.T @ Rrel
        out["obj_yaw"] = math.atan2(dR[1, 0], dR[0, 0])
        ten = np.zeros(self.n_ropes)
        if self.n_ropes:
            nef = d.nefc
            mask = d.efc_type[:nef] == self._limit_tendon
            np.add.at(ten, d.efc_id[:nef][mask], d.efc_force[:nef][mask])
        out["tensions"] = ten
        return out

    def rope_directions(self) -> np.ndarray:
        """Unit vectors from each anchor to the pivot, world orientation, (n_ropes, 3)."""
        p_t, C = self._tray_pose()
        a = p_t + self.system.anchor_points_body @ C.T
        return -a / np.linalg.norm(a, axis=1, keepdims=True)


def _control_steps(dt: float, timestep: float = TIMESTEP) -> int:
    n_sub = dt / timestep
    if abs(n_sub - round(n_sub)) > 1e-6 or round(n_sub) < 1:
        raise ValueError(f"dt must be a positive multiple of the MuJoCo timestep {timestep:g} s, got {dt}")
    return int(round(n_sub))


def simulate_mujoco(system: TraySystem, controller: Controller, duration: float = 16.0, dt: float = 0.01,
                    mode: str = "hanging", initial_rotvec: np.ndarray | None = None,
                    initial_omega_body: np.ndarray | None = None, rest_rotvec: np.ndarray | None = None,
                    progress: Callable[[int, int], None] | None = None, plant: MujocoPlant | None = None,
                    meta: dict[str, Any] | None = None, numerics: Numerics | None = None) -> MujocoResult:
    """Run ``controller`` on the MuJoCo model of ``system`` for ``duration`` s.

    Same protocol and start as :func:`traydesign.sim.simulate`: the pivot at the origin at rest,
    every ``dt`` the controller gets an :class:`Observation` (world frame) and returns the pivot
    acceleration (world, m/s^2, shape (3,)), held for ``dt`` (``dt / timestep`` MuJoCo steps).

    Parameters
    ----------
    system : TraySystem
    controller : Controller
    duration, dt : float
        s; ``dt`` a multiple of the timestep; at most :data:`MAX_STEPS` MuJoCo steps.
    mode : {'hanging', 'static'}
    initial_rotvec, initial_omega_body : array (3,), optional
        Initial tray orientation (rotation vector, rad) and angular velocity (tray frame, rad/s),
        applied to tray and object together after they settled; hanging tray only.
    rest_rotvec : array (3,), optional
        The orientation (rotation vector, rad) tray and object settle in before ``t = 0``
        (default level); hanging tray only (see :meth:`MujocoPlant.reset`).
    progress : callable(k, n), optional
    plant : MujocoPlant, optional
        Reuse a compiled model (it is reset).
    meta : dict, optional
        Stored with the result.
    numerics : Numerics, optional
        MuJoCo's step and time constants (default :data:`NUMERICS`; a given ``plant`` must have them).
    """
    from .sim import _positive, _vec3

    duration, dt = _positive("duration", duration), _positive("dt", dt)
    if dt > duration:
        raise ValueError(f"dt must not exceed duration ({dt} > {duration})")
    num = NUMERICS if numerics is None else numerics
    n_sub = _control_steps(dt, num.timestep)
    n = int(round(duration / dt))
    if n * n_sub > MAX_STEPS:
        raise ValueError(f"duration: {n * n_sub} MuJoCo steps exceed the limit of {MAX_STEPS}")
    x0 = None if initial_rotvec is None else _vec3("initial_rotvec", initial_rotvec)
    w0 = None if initial_omega_body is None else _vec3("initial_omega_body", initial_omega_body)
    x_rest = None if rest_rotvec is None else _vec3("rest_rotvec", rest_rotvec)
    if plant is None:
        plant = MujocoPlant(system, mode, num)
    elif plant.system != system or plant.mode != mode or plant.numerics != num:
        raise ValueError("plant: built for a different system, mode or numerics")
    plant.reset(x0, w0, x_rest)
    T = np.arange(n) * dt
    U, R, RD, RT, VT, W, DISP = (np.zeros((n, 3)) for _ in range(7))
    CS = np.zeros((n, 3, 3))
    YAW = np.zeros(n)
    TEN = np.zeros((n, plant.n_ropes))
    r, rd = np.zeros(3), np.zeros(3)
    controller.reset()
    wall0 = time.perf_counter()
    for k in range(n):
        t = k * dt
        s = plant.read()
        r_tray, v_tray = r + s["p_tray"], rd + s["v_tray"]
        R[k], RD[k], RT[k], VT[k], CS[k], W[k] = r, rd, r_tray, v_tray, s["C"], s["omega"]
        DISP[k], YAW[k], TEN[k] = s["obj_disp"], s["obj_yaw"], s["tensions"]
        u = controller(t, Observation(t, r.copy(), rd.copy(), r_tray.copy(), v_tray.copy()))
        try:
            u = np.asarray(u, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"controller: must return 3 numbers, got {u!r} at t = {t:g} s") from None
        if u.shape != (3,) or not np.isfinite(u).all():
            raise ValueError(f"controller: must return 3 finite numbers, got {u} at t = {t:g} s")
        U[k] = u
        plant.step(u, n_sub)
        r = r + rd * dt + 0.5 * u * dt * dt  # exact for u held over the step
        rd = rd + u * dt
        if progress is not None:
            progress(k + 1, n)
    wall = time.perf_counter() - wall0
    md = {"engine": "mujoco", "system": to_dict(system), "mode": mode, "dt": dt, "duration": duration,
          "timestep": num.timestep, "contact_solref": list(num.contact_solref),
          "rope_solref": list(num.rope_solref), "version": __version__, "wall_s": wall, "steps": n}
    md.update(meta or {})
    return MujocoResult(T, U, R, RD, RT, VT, CS, W, DISP, YAW, TEN, md)
