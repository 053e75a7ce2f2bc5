"""The condensed QP of the linear MPC: its settings, the friction surrogate and the construction.

Model: the reduced linearization ``A'``, ``B'`` of the spherical pendulum (the LQR's model,
:func:`traydesign.models.linearize_reduced`), with the integral state ``gamma`` for
offset-free pivot positioning (as the paper's LQR; ``integral=False`` drops it), discretized
exactly with a zero-order hold at the base's period ``dt`` (25 Hz).  Cost: the LQR-type
continuous cost ``int x'Qx + u'Ru`` sampled exactly (Van Loan), with the discrete Riccati
solution as terminal cost, so that without active constraints the MPC *is* the sampled-data
LQR of its weights.  Constraints over the horizon, all as inscribed polygons (so the true norm
bound holds):

* ``||u_k|| <= a_max`` (hard);
* ``||r_dot_k|| <= v_max`` (soft: one slack, heavy penalty, so the QP is always feasible);
* optional friction-margin surrogate (soft): the object's tray-frame shear force, linearized
  from :func:`traydesign.models.contact_demand` in the state and input,
  ``||F_xy|| <= mu F_z - n_c s_min`` (for this contact model ``s* = (mu F_z - ||F_xy||) / n_c``
  exactly where normal forces stay positive, see :func:`shear_model`).

Condensing eliminates the states: the decision vector is ``U`` (2N inputs, or one input per
move block) plus the slacks, with a dense Hessian, so an active-set dense solver (``daqp``)
solves it.  Only the gradient and the constraint bounds depend on the MPC state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ... import limits as _limits
from ...models import contact_demand, linearize_reduced
from ...params import TraySystem
from ..lqr import GAMMA_MAX_DEFAULT, NOINT_INDEX

#: CasADi conic plugins that generate C code (CasADi 3.8.2); see the module docstring.
CODEGEN_PLUGINS = ("daqp", "osqp", "highs", "qrqp")
#: daqp's own iteration limit per solve (its default settings): the largest iteration budget
DAQP_ITER_LIMIT = int(_limits.QP_ITERATIONS.value)


def iter_budget_check(n):
    """``n`` if it is ``None`` or an integer in 1..1000 (daqp's own limit), else ``ValueError``."""
    if n is None:
        return None
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= DAQP_ITER_LIMIT:
        raise ValueError(f"iter_budget must be an integer from 1 to {DAQP_ITER_LIMIT} or None, got {n!r}")
    return int(n)


# --------------------------------------------------------------------------- friction surrogate
@dataclass(frozen=True)
class ShearModel:
    """Object contact force linearized at the hanging equilibrium (body frame, N).

    ``F_xy ~= Jx @ x' + Ju @ u'`` with ``x'`` the reduced 10-state (``STATE_NAMES``) and
    ``u'`` (2,); ``F_z ~= normal``.  ``mu`` and ``n_contacts`` from the system.
    """

    Jx: np.ndarray
    Ju: np.ndarray
    normal: float
    mu: float
    n_contacts: int

    def margin(self, x: np.ndarray, u: np.ndarray) -> float:
        """Linear estimate of ``s*`` (N): ``(mu F_z - ||F_xy||) / n_c``."""
        f = self.Jx @ np.asarray(x, float) + self.Ju @ np.asarray(u, float)[:2]
        return float((self.mu * self.normal - np.linalg.norm(f)) / self.n_contacts)


def shear_model(system: TraySystem) -> ShearModel:
    """Linearize the object's contact force of ``system`` (hanging tray) in ``delta`` and ``u``.

    Small rotation ``C = 1 + phi^x`` of the hanging tray moves the unit vector to the CoM by
    ``delta_xy = (-phi_y, phi_x)``; the force depends on ``omega`` and the pivot velocity only
    quadratically, so its Jacobian has columns for ``delta_xy`` and ``u_xy`` only.
    """
    fn = contact_demand(system.tray_body, system.object_body, False)
    d, u = ca.SX.sym("d", 2), ca.SX.sym("u", 2)
    phi = ca.vertcat(d[1], -d[0], 0)
    C = ca.SX.eye(3) + ca.skew(phi)
    F = fn(C, ca.SX.zeros(3), ca.SX.zeros(3), ca.vertcat(u, 0))[2][3:6]
    jac = ca.Function("shear_jac", [d, u], [F, ca.jacobian(F[:2], d), ca.jacobian(F[:2], u)])
    F0, Jd, Ju = (np.array(v) for v in jac(np.zeros(2), np.zeros(2)))
    Jx = np.zeros((2, 10))
    Jx[:, 4:6] = Jd
    return ShearModel(Jx, Ju, float(F0[2, 0]), float(system.mu), int(system.n_contacts))


# --------------------------------------------------------------------------- design
@dataclass(frozen=True)
class MPCConfig:
    """MPC settings.  ``length`` model length (m); ``dt`` (s); ``horizon`` (s); LQR-like
    weights ``q``, ``r`` (scalars times identity); ``a_max`` (m/s^2); ``v_max`` (m/s);
    ``sides`` of the polygons; ``friction`` a :class:`ShearModel` or ``None`` with the
    required ``s_min`` (N); ``integral`` offset-free integral state with anti-windup
    ``gamma_max`` (m s); ``plugin`` the CasADi conic plugin; ``slack_weight`` the penalty of
    the soft constraints; ``state_steps`` where the soft speed and friction constraints are
    imposed: ``'all'`` prediction steps, or ``'blocks'``, the end (speed) and first step
    (friction) of every input block -- about half the QP rows of the default horizon, for a
    cheaper solve.  The speed bound loses nothing (within a block the input is constant, so
    the velocity is linear in the step and the polygon's worst case is at an end); the
    friction surrogate is not checked inside a block.  ``iter_budget`` daqp iterations per step
    (a real-time bound on the solve; ``None``: every solve runs to its end): a solve that needs
    more stops there, the step uses the unconstrained law ``-K x`` and the next step continues
    from the working set reached (:class:`~.workspace.QPWorkspace`)."""

    length: float
    dt: float = 0.04
    horizon: float = 2.0
    q: float = 1.0
    r: float = 0.1
    a_max: float = 1.0
    v_max: float = 1.0
    sides: int = 16
    friction: ShearModel | None = None
    s_min: float = 0.0
    integral: bool = True
    gamma_max: float = GAMMA_MAX_DEFAULT
    plugin: str = "daqp"
    slack_weight: float = 1e5
    blocks: tuple[int, ...] | None = None  # input move-blocking lengths (sum = n_steps); None: none
    state_sides: int = 8  # polygon sides of the (soft) speed and friction constraints
    state_steps: str = "all"  # prediction steps of the soft state constraints: "all" or "blocks" (block ends)
    input_weight_ref: float = 0.0  # > 0: safety-filter mode, cost w ||u_0 - u_ref||^2 added
    q_diag: tuple[float, ...] | None = None  # per-pair state weights (gamma, r, delta, r_dot, delta_dot); overrides q
    quiet_q_diag: tuple[float, ...] | None = None  # scheduled mode: weights of the near-rest QP
    blend: tuple[float, float] | None = None  # scheduled mode: swing amplitudes (a0, a1), rad
    swing_omega: float | None = None  # rad/s of the blend's amplitude; None: sqrt(g / length)
    iter_budget: int | None = None  # daqp iterations per step; None: unbounded (daqp's limit)

    def __post_init__(self):
        for name in ("length", "dt", "horizon", "a_max", "v_max", "r", "gamma_max", "slack_weight"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be a positive number, got {val}")
        if not (math.isfinite(self.q) and self.q >= 0):
            raise ValueError(f"q must be non-negative, got {self.q}")
        if self.q_diag is not None and (len(self.q_diag) != 5 or not all(
                math.isfinite(v) and v >= 0 for v in self.q_diag)):
            raise ValueError("q_diag must be 5 non-negative weights (gamma, r, delta, r_dot, delta_dot), "
                             f"got {self.q_diag}")
        if self.quiet_q_diag is not None:
            if len(self.quiet_q_diag) != 5 or not all(math.isfinite(v) and v >= 0 for v in self.quiet_q_diag):
                raise ValueError(f"quiet_q_diag must be 5 non-negative weights, got {self.quiet_q_diag}")
            if self.blend is None or len(self.blend) != 2 or not (0 <= self.blend[0] < self.blend[1]):
                raise ValueError(f"blend must be two amplitudes 0 <= a0 < a1 (rad) with quiet_q_diag, got {self.blend}")
        if self.swing_omega is not None and not (math.isfinite(self.swing_omega) and self.swing_omega > 0):
            raise ValueError(f"swing_omega must be positive, got {self.swing_omega}")
        if int(self.sides) != self.sides or self.sides < 4:
            raise ValueError(f"sides must be an integer >= 4, got {self.sides}")
        if self.horizon < self.dt:
            raise ValueError(f"horizon must be at least dt, got {self.horizon}")
        _limits.steps("horizon", self.horizon, self.dt, _limits.MPC_STEPS)  # before any QP is built
        if int(self.state_sides) != self.state_sides or self.state_sides < 4:
            raise ValueError(f"state_sides must be an integer >= 4, got {self.state_sides}")
        iter_budget_check(self.iter_budget)
        if self.state_steps not in ("all", "blocks"):
            raise ValueError(f"state_steps must be 'all' or 'blocks', got {self.state_steps!r}")
        if self.blocks is not None and (sum(self.blocks) != self.n_steps or min(self.blocks) < 1):
            raise ValueError(f"blocks must be positive and sum to the {self.n_steps} horizon steps, got {self.blocks}")
        if self.plugin not in ("daqp", "osqp", "highs", "qrqp", "qpoases", "proxqp", "piqp"):
            raise ValueError(f"plugin: unknown conic plugin {self.plugin!r}")

    @property
    def n_steps(self) -> int:
        return int(round(self.horizon / self.dt))

    @property
    def block_lengths(self) -> tuple[int, ...]:
        return tuple(self.blocks) if self.blocks is not None else (1,) * self.n_steps


def state_weights(cfg: MPCConfig) -> np.ndarray:
    """Diagonal of the state weight ``Q`` (10,) or (8,) without the integral, in
    :data:`~traydesign.models.STATE_NAMES` order."""
    pairs = (cfg.q,) * 5 if cfg.q_diag is None else tuple(cfg.q_diag)
    w = np.repeat(np.asarray(pairs, float), 2)
    return w if cfg.integral else w[2:]


def default_blocks(n_steps: int) -> tuple[int, ...]:
    """Move blocking for ``n_steps``: single steps first, then blocks growing to 8 steps."""
    out, k, pattern = [], 0, [1] * 6 + [2] * 4 + [3] * 4 + [4] * 2
    for b in pattern:
        if k + b > n_steps:
            break
        out.append(b)
        k += b
    while k < n_steps:
        b = min(8, n_steps - k)
        out.append(b)
        k += b
    return tuple(out)


def discretize(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, dt: float):
    """Exact ZOH discretization and sampled cost (Van Loan): ``Ad``, ``Bd``, ``Qd``, ``Rd``, ``Nd``
    with ``int_0^dt x'Qx + u'Ru = x_k' Qd x_k + 2 x_k' Nd u_k + u_k' Rd u_k``."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    W = sla.block_diag(Q, R)
    big = np.zeros((2 * (n + m), 2 * (n + m)))
    big[: n + m, : n + m] = -M.T
    big[: n + m, n + m:] = W
    big[n + m:, n + m:] = M
    F = sla.expm(big * dt)
    phi = F[n + m:, n + m:]
    Wd = phi.T @ F[: n + m, n + m:]
    Wd = (Wd + Wd.T) / 2
    return phi[:n, :n], phi[:n, n:], Wd[:n, :n], Wd[n:, n:], Wd[:n, n:]


def _polygon(sides: int) -> tuple[np.ndarray, float]:
    """Facet normals (sides, 2) of the polygon inscribed in the unit circle with a vertex on +x,
    and the facet offset ``cos(pi / sides)``."""
    ang = math.pi / sides + 2 * math.pi * np.arange(sides) / sides
    return np.column_stack([np.cos(ang), np.sin(ang)]), math.cos(math.pi / sides)


@dataclass
class CondensedQP:
    """``min 0.5 z'Hz + (G x0 + g0)'z  s.t.  A z <= b0 + Bx x0,  lbx <= z <= ubx`` with
    ``z = [w (n_u), slacks]``, ``U = Tb w`` (move blocking; ``Tb = 1`` without it); ``x0`` the MPC state (nx,) and, in safety-filter mode, ``u_ref``
    appended (so ``x0`` is (nx + 2,))."""

    H: np.ndarray
    G: np.ndarray
    g0: np.ndarray
    A: np.ndarray
    b0: np.ndarray
    Bx: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    nx: int
    n_u: int
    rows: dict[str, slice] = field(default_factory=dict)


def build_qp(cfg: MPCConfig) -> tuple[CondensedQP, dict]:
    """The condensed QP of ``cfg`` and the model matrices (``Ad``, ``Bd``, ``P``, ``K``...)."""
    A, B = linearize_reduced(cfg.length)
    idx = list(range(10)) if cfg.integral else NOINT_INDEX
    A, B = A[np.ix_(idx, idx)], B[idx]
    nx, N = len(idx), cfg.n_steps
    Q, R = np.diag(state_weights(cfg)), cfg.r * np.eye(2)
    Ad, Bd, Qd, Rd, Nd = discretize(A, B, Q, R, cfg.dt)
    P = sla.solve_discrete_are(Ad, Bd, Qd, Rd, s=Nd)
    K = np.linalg.solve(Rd + Bd.T @ P @ Bd, Bd.T @ P @ Ad + Nd.T)
    # prediction X = Phi x0 + Gam U, X = [x_0; ...; x_N]
    Phi = np.zeros(((N + 1) * nx, nx))
    Gam = np.zeros(((N + 1) * nx, 2 * N))
    Phi[:nx] = np.eye(nx)
    for k in range(1, N + 1):
        Phi[k * nx:(k + 1) * nx] = Ad @ Phi[(k - 1) * nx:k * nx]
        Gam[k * nx:(k + 1) * nx] = Ad @ Gam[(k - 1) * nx:k * nx]
        Gam[k * nx:(k + 1) * nx, 2 * (k - 1):2 * k] = Bd
    Qbar = sla.block_diag(*([Qd] * N + [P]))
    Nbar = np.zeros(((N + 1) * nx, 2 * N))
    for k in range(N):
        Nbar[k * nx:(k + 1) * nx, 2 * k:2 * k + 2] = Nd
    Rbar = sla.block_diag(*([Rd] * N))
    Huu = 2 * (Gam.T @ Qbar @ Gam + Gam.T @ Nbar + Nbar.T @ Gam + Rbar)
    Gux = 2 * (Gam.T @ Qbar @ Phi + Nbar.T @ Phi)
    # move blocking U = Tb w: each block of steps shares one input
    blocks = cfg.block_lengths
    Tb = np.zeros((2 * N, 2 * len(blocks)))
    k = 0
    for j, b in enumerate(blocks):
        for i in range(k, k + b):
            Tb[2 * i:2 * i + 2, 2 * j:2 * j + 2] = np.eye(2)
        k += b
    nw = Tb.shape[1]
    Huu, Gux = Tb.T @ Huu @ Tb, Tb.T @ Gux
    Gam = Gam @ Tb
    ref = cfg.input_weight_ref > 0
    nref = 2 if ref else 0
    if ref:  # safety filter: + w ||u_0 - u_ref||^2, u_ref the last 2 entries of the parameter
        Huu[:2, :2] += 2 * cfg.input_weight_ref * np.eye(2)
    Gux = np.hstack([Gux, np.zeros((nw, nref))])
    if ref:
        Gux[:2, nx:] = -2 * cfg.input_weight_ref * np.eye(2)
    D, c = _polygon(cfg.sides)
    Ds, cs = _polygon(cfg.state_sides)
    rows_A, rows_b, rows_x, rows = [], [], [], {}
    n_s = 1 + (cfg.friction is not None)  # slacks: speed, friction
    nz = nw + n_s

    def add(name, Az, b, Bx):
        start = sum(len(r) for r in rows_A)
        rows_A.append(Az)
        rows_b.append(b)
        rows_x.append(Bx)
        rows[name] = slice(start, start + len(Az))

    # ||u_k|| <= a_max (hard)
    Au = np.kron(np.eye(len(blocks)), D)
    add("input", np.hstack([Au, np.zeros((len(Au), n_s))]), np.full(len(Au), c * cfg.a_max),
        np.zeros((len(Au), nx + nref)))
    # soft state constraints at the steps ks (1..N): every step, or the end of every input block
    ks = list(range(1, N + 1)) if cfg.state_steps == "all" else list(np.cumsum(blocks))
    # ||r_dot_k|| <= v_max (soft)
    iv = nx - 4  # r_dot_x index: [.., r_dot (2), delta_dot (2)]
    Sv = np.zeros((2 * len(ks), (N + 1) * nx))
    for j, k in enumerate(ks):
        Sv[2 * j:2 * j + 2, k * nx + iv:k * nx + iv + 2] = np.eye(2)
    Dv = np.kron(np.eye(len(ks)), Ds)
    Av = np.hstack([Dv @ Sv @ Gam, -np.ones((len(Dv), 1)), np.zeros((len(Dv), n_s - 1))])
    add("speed", Av, np.full(len(Dv), cs * cfg.v_max), np.hstack([-Dv @ Sv @ Phi, np.zeros((len(Dv), nref))]))
    if cfg.friction is not None:
        fm = cfg.friction
        Jx = fm.Jx[:, idx]
        # the shear at step k depends on x_k and u_k: steps 0..N-1 (all), or each block's first step
        kf = list(range(N)) if cfg.state_steps == "all" else [0] + [int(k) for k in np.cumsum(blocks)[:-1]]
        Sf = np.zeros((2 * len(kf), (N + 1) * nx))
        Su = np.zeros((2 * len(kf), 2 * N))
        for j, k in enumerate(kf):
            Sf[2 * j:2 * j + 2, k * nx:(k + 1) * nx] = Jx
            Su[2 * j:2 * j + 2, 2 * k:2 * k + 2] = fm.Ju
        Fu = Sf @ Gam + Su @ Tb
        Df = np.kron(np.eye(len(kf)), Ds)
        bound = cs * (fm.mu * fm.normal - fm.n_contacts * cfg.s_min)
        add("friction", np.hstack([Df @ Fu, np.zeros((len(Df), 1)), -np.ones((len(Df), 1))]),
            np.full(len(Df), bound), np.hstack([-Df @ Sf @ Phi, np.zeros((len(Df), nref))]))
    H = np.zeros((nz, nz))
    H[:nw, :nw] = Huu
    H[nw:, nw:] = 2 * cfg.slack_weight * np.eye(n_s)
    H = (H + H.T) / 2
    G = np.vstack([Gux, np.zeros((n_s, nx + nref))])
    g0 = np.concatenate([np.zeros(nw), np.full(n_s, cfg.slack_weight)])
    lbx = np.concatenate([np.full(nw, -cfg.a_max), np.zeros(n_s)])
    ubx = np.concatenate([np.full(nw, cfg.a_max), np.full(n_s, np.inf)])
    qp = CondensedQP(H, G, g0, np.vstack(rows_A), np.concatenate(rows_b), np.vstack(rows_x), lbx, ubx, nx,
                     nw, rows)
    return qp, {"Ad": Ad, "Bd": Bd, "Qd": Qd, "Rd": Rd, "Nd": Nd, "P": P, "K": K, "index": idx, "Tb": Tb}

