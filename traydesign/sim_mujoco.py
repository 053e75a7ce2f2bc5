"""A second physics engine: the tray, its ropes and the object as a MuJoCo contact model.

:class:`MujocoPlant` implements :class:`traydesign.engine.PlantProtocol` on a MuJoCo model
built from a :class:`~traydesign.params.TraySystem` by :func:`model_xml`; :func:`simulate_mujoco`
runs any controller of :mod:`traydesign.controllers.base` on it with
:func:`traydesign.engine.run`, into the same :class:`~traydesign.engine.SimResult` as the
rigid-object engine.  Unlike :func:`traydesign.sim.simulate`, which holds the object rigidly and
reports the friction margin ``s*``, MuJoCo lets the object slide and tip: the result records the
object's displacement relative to the tray (``obj_disp``, ``obj_yaw``: position in the tray's
plane and yaw), the tray's swing and the rope tensions.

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
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from .controllers.base import Controller
from .engine import Channel, PlantState, SimResult, StepOutput, run
from .models import so3_exp
from .params import G_WORLD, RigidBody, TraySystem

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


# --------------------------------------------------------------------------- engine
class MujocoPlant:
    """The compiled MuJoCo model of one system and mode, with its data and the ids it reads; the
    MuJoCo engine of :class:`traydesign.engine.PlantProtocol`.

    The pivot's own trajectory (world frame) is integrated exactly with ``u`` held over each
    control step; each :meth:`observe` records the object's displacement and yaw in the tray
    frame and the rope tensions.
    """

    engine = "mujoco"
    stepped: tuple[Channel, ...] = ()
    keeps_matrices = True  #: the tilt the studies report is that of MuJoCo's own matrices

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
        self.observed = (Channel("obj_disp", (3,)), Channel("obj_yaw"), Channel("tensions", (self.n_ropes,)))
        self._n_sub = 1
        self.r, self.r_dot = np.zeros(3), np.zeros(3)

    def reset(self, initial_rotvec: np.ndarray | None = None, initial_omega_body: np.ndarray | None = None,
              rest_rotvec: np.ndarray | None = None) -> None:
        """Settle for :data:`SETTLE_S` under gravity, then (hanging tray) turn tray and object
        rigidly about the pivot by ``initial_rotvec`` and give both ``initial_omega_body``; the
        pivot at the origin at rest.  ``rest_rotvec`` (hanging tray): the orientation the two
        settle in (default level), the hanging equilibrium of an offset object, where the
        settling does not start a swing."""
        mj, m, d = self._mj, self.model, self.data
        self.r, self.r_dot = np.zeros(3), np.zeros(3)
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

    def advance(self, u_world: np.ndarray, n_sub: int) -> None:
        """``n_sub`` MuJoCo steps with the pivot acceleration ``u_world`` held (the model in the
        pivot's frame: gravity ``g - u``)."""
        mj, m, d = self._mj, self.model, self.data
        m.opt.gravity[:] = G_WORLD - u_world
        mj.mj_step(m, d, nstep=n_sub)

    # -- the engine protocol (traydesign.engine) ----------------------------------------
    def prepare(self, dt: float, n_steps: int) -> None:
        """``dt`` a multiple of the MuJoCo timestep; at most :data:`MAX_STEPS` MuJoCo steps."""
        n_sub = control_steps(dt, self.numerics.timestep)
        if n_steps * n_sub > MAX_STEPS:
            raise ValueError(f"duration: {n_steps * n_sub} MuJoCo steps exceed the limit of {MAX_STEPS}")
        self._n_sub = n_sub

    def observe(self) -> PlantState:
        """The world-frame state: the pivot's, plus the pivot-frame state of :meth:`read`."""
        s = self.read()
        r, rd = self.r, self.r_dot
        return PlantState(r, rd, s["C"], s["omega"], r + s["p_tray"], rd + s["v_tray"],
                          (s["obj_disp"], s["obj_yaw"], s["tensions"]))

    def step(self, t: float, u_world: np.ndarray, dt: float) -> StepOutput:
        """``dt / timestep`` MuJoCo steps, the pivot integrated exactly for ``u`` held."""
        self.advance(u_world, self._n_sub)
        r, rd = self.r, self.r_dot
        self.r = r + rd * dt + 0.5 * u_world * dt * dt
        self.r_dot = rd + u_world * dt
        return StepOutput()

    def describe(self) -> dict[str, Any]:
        num = self.numerics
        return {"timestep": num.timestep, "contact_solref": list(num.contact_solref),
                "rope_solref": list(num.rope_solref)}

    def fields(self, recorded: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return dict(recorded)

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


def control_steps(dt: float, timestep: float = TIMESTEP) -> int:
    """MuJoCo steps per control step ``dt`` (s); ``ValueError`` unless a positive whole number."""
    n_sub = dt / timestep
    if abs(n_sub - round(n_sub)) > 1e-6 or round(n_sub) < 1:
        raise ValueError(f"dt must be a positive multiple of the MuJoCo timestep {timestep:g} s, got {dt}")
    return int(round(n_sub))


def simulate_mujoco(system: TraySystem, controller: Controller, duration: float = 16.0, dt: float = 0.01,
                    mode: str = "hanging", *, numerics: Numerics | None = None,
                    rest_rotvec: np.ndarray | None = None, initial_rotvec: np.ndarray | None = None,
                    initial_omega_body: np.ndarray | None = None, target_world: np.ndarray | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    meta: dict[str, Any] | None = None) -> SimResult:
    """Run ``controller`` on a new :class:`MujocoPlant` of ``system`` in ``mode``
    (``'hanging'`` or ``'static'``) with ``numerics`` (default :data:`NUMERICS`) for
    ``duration`` s: :func:`traydesign.engine.run`, the same protocol and start as
    :func:`traydesign.sim.simulate` (see :meth:`MujocoPlant.reset`); ``dt`` a multiple of the
    timestep, at most :data:`MAX_STEPS` MuJoCo steps.  To reuse a compiled model, build the
    plant and call ``run``.
    """
    return run(MujocoPlant(system, mode, numerics), controller, duration, dt, initial_rotvec=initial_rotvec,
               initial_omega_body=initial_omega_body, rest_rotvec=rest_rotvec, target_world=target_world,
               progress=progress, meta=meta)
