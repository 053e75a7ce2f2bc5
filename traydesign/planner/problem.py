"""The minimum-time non-sliding transport as a block-structured NLP (generator form).

Decision variables (one input shared by every model, every model with its own state):

* ``T`` (s; fixed by its bounds on a control grid), the required margin ``s_req`` (N; fixed by its
  bounds, so a continuation on it re-solves the same NLP), a constant zero (the input before
  and after the move, for the jerk rows);
* the pivot acceleration ``a_k`` along ``d`` (m/s^2, world frame) on ``n`` intervals, the
  pivot position and speed along ``d`` at the ``n + 1`` nodes;
* per model: the pendulum state ``z = [vec(C), omega]`` (body frame) at the nodes and, at each
  of the ``2 n`` evaluation points (both ends of every interval, with that interval's input),
  the contact forces in **generator form**: ``f_i = sum_j lambda_ij e_j + (s_req / mu) e_z``
  with ``e_j = (mu cos phi_j, mu sin phi_j, 1)`` (body frame) the edges of the inscribed
  ``K``-sided friction pyramid (a vertex along the move) and ``lambda_ij >= 0``, and the rope
  tensions ``>= 0``.  ``mu f_z - ||f_xy|| >= s_req`` holds for every such force (the pyramid
  lies inside the cone), and every force in the shifted pyramid has such weights: the same
  feasible set as the pyramid's facet rows, without their degenerate apex (an unloaded contact
  activates all ``K`` facets at once; here it is ``K`` simple bounds).

Constraints, each a stage-sized SX function (:mod:`traydesign.planner.blocks`): the pivot's
exact kinematics per interval, RK4 (2 steps) of the combined pendulum per interval and model,
the object's Newton-Euler wrench and the rope balance per evaluation point and model, the jerk
rows ``|a_{k+1} - a_k| <= j_max T / n`` (from and to zero), and the tray at rest on arrival in
the plane of the move.  The models with exact rest rows (the nominal one and those displaced
along the move) get them as Newton divided differences over their equivalent pendulum lengths
(:func:`divided_rest_fn`): the same equalities, recombined by an invertible triangular map; a
model that swings exactly like an earlier one (:func:`twins`: the object as far behind the
nominal position as another is ahead) gets none, its rows would repeat that one's.  With each
model's own rows (``RestRows.PER_MODEL``) the twins made the constraints rank deficient and the
rest nearly parallel: IPOPT regularised the Hessian by up to 1e10 and stopped at "acceptable"
points above the optimum (0.5 m robust to 2 cm: 1.8995 s where the facet NLP and the divided
rows give 1.8318 s; 4 m robust to 4.4 cm: 4.5937 s in 36 CPU s, divided 4.5612 s in 10 s) or
not at all (3.15 m robust to 5 cm in 8 directions: no answer in 60 CPU s, divided 10 s).

Objective: ``T`` (free time) or the squared input increments (grid), plus ``FORCE_WEIGHT`` times
the squared weights (one force distribution out of the flat set).  The **elastic** grid problem
(``elastic=True``) frees ``s_req`` up to the required margin and maximizes it instead of smoothing
the input: its optimum is the largest margin every row keeps on that grid, capped at the
required one, so an optimum below the required margin says the grid is too short, with a number.
Like IPOPT's infeasibility detection (which gets there through a restoration phase; on the
scoreboard's plans 1.6 to 3.2 times the iterations), it is a local verdict: the NLP is not
convex, and a local maximum of the margin is not a global one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..models import contact_demand, inverse_inertia
from ..params import G_WORLD, TraySystem
from .blocks import BlockNLP
from .bounds import equivalent_length
from .model import REST, RestRows, TrayKind, TrayStart, geometry

FACETS = 8  #: sides of the inscribed friction pyramid (edges of its generator form)
FORCE_WEIGHT = 1e-6  #: objective weight of the squared generator weights (s/N^2, or (m/s^2)^2/N^2 on a grid)
SUBSTEPS = 2  #: RK4 steps per interval
#: on arrival, for a model with the object off the line of the move (an offset across it):
#: |d . C c| (m) and |(z x d) . C omega| (rad/s) at most these.  Such a model swings along the move
#: almost exactly like the nominal one, so equalities would make nearly dependent rows, on which
#: IPOPT stalls at a constraint violation of ~1e-7 (the 4-direction plan: 500 iterations, no
#: answer); this band leaves < 1 mm/s of residual speed of the tray's CoM (0.3 m below the pivot,
#: 5.7 rad/s).  The other models keep equalities: a band on all of them buys speed from the slack
#: (0.5 m, 2 cm along the move: 1.735 s instead of 1.833 s), which is not the same problem
REST_TOL = np.array([1e-4, 1e-3])
#: m: a model whose object is displaced at most this far from the nominal one's (along the move
#: too) gets the band as well: its exact rest rows would nearly repeat the nominal model's, and
#: IPOPT stalls on them (a 0.7 mm robust plan, 4.65 m: not established in 60 CPU s; a 2 mm one,
#: 3.26 m: 39 s).  With the band both are checked at the nominal optimum and met (2-3 s); where
#: the exact rows converge too (1.4-2 mm offsets, 2 and 8 directions) the duration agrees to 6e-6 s
NEAR_OFFSET = 2e-3
#: objective weight ((m/s^2)^2/N, the grid objective's unit per newton) of the margin in the
#: elastic problem: it dominates the generator weights' regularization (FORCE_WEIGHT), which picks
#: one force distribution out of the flat set
ELASTIC_WEIGHT = 100.0
#: N, the elastic problem's lowest margin: a bound that keeps IPOPT's iterates finite (an optimum
#: on it says only that the largest margin is at most this)
ELASTIC_FLOOR = -1.0


@dataclass(frozen=True)
class Layout:
    """Where each variable group sits in ``x`` (index arrays)."""

    T: int
    s_req: int
    zero: int
    A: np.ndarray        #: (n,)
    P: np.ndarray        #: (n + 1,)
    V: np.ndarray        #: (n + 1,)
    Z: list              #: per model (n + 1, 12) or None (static)
    W: list              #: per model (2 n, n_w)
    n_x: int


def _kinematics_fn(n: int) -> ca.Function:
    y = ca.SX.sym("y", 6)  # p_k, p_k1, v_k, v_k1, a_k, T
    h = y[5] / n
    return ca.Function("kinematics", [y], [ca.vertcat(y[1] - y[0] - h * y[2] - 0.5 * h * h * y[4],
                                                      y[3] - y[2] - h * y[4])])


#: parameters of the dynamics block: direction d (3, world), 1 / n, first moment m c (3, body,
#: kg m), inertia about the pivot (9, column-major, kg m^2) and its (pseudo-)inverse (9)
N_DYN_PARAMS = 25


def _pendulum_rhs(z, u, q):
    """``z_dot`` of the combined pendulum (as :func:`traydesign.models.pendulum3d`) with its
    inertial parameters ``q = [m c (3), I (9), I^-1 (9)]`` as symbols."""
    C, w = ca.reshape(z[:9], 3, 3), z[9:12]
    h, inertia, inv = q[:3], ca.reshape(q[3:12], 3, 3), ca.reshape(q[12:21], 3, 3)
    w_dot = inv @ (ca.cross(h, C.T @ (ca.DM(G_WORLD) - u)) - ca.cross(w, inertia @ w))
    return ca.vertcat(ca.reshape(C @ ca.skew(w), 9, 1), w_dot)


def dynamics_fn() -> ca.Function:
    """``[z_k (12), z_k1 (12), a_k, T], params -> z_k1 - RK4(z_k)`` over ``T / n`` with the input
    ``a_k d``: every system and grid share it (their numbers are the parameters)."""
    y, q = ca.SX.sym("y", 26), ca.SX.sym("q", N_DYN_PARAMS)
    qq = q[4:]
    dt = y[25] * q[3] / SUBSTEPS
    u = y[24] * q[:3]
    z = y[:12]
    for _ in range(SUBSTEPS):
        k1 = _pendulum_rhs(z, u, qq)
        k2 = _pendulum_rhs(z + dt / 2 * k1, u, qq)
        k3 = _pendulum_rhs(z + dt / 2 * k2, u, qq)
        k4 = _pendulum_rhs(z + dt * k3, u, qq)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("pendulum_interval", [y, q], [y[12:24] - z])


def dynamics_params(m: TraySystem, d3: np.ndarray, n: int) -> np.ndarray:
    body = m.combined_body
    inertia = body.inertia_pivot
    return np.concatenate([d3, [1.0 / n], body.h, inertia.ravel(order="F"),
                           inverse_inertia(inertia).ravel(order="F")])


def edges(mu: float, angle: float, k: int = FACETS) -> np.ndarray:
    """(3, k) edges ``(mu cos phi_j, mu sin phi_j, 1)`` of the inscribed pyramid, ``phi_j = angle
    + 2 pi j / k`` (body frame; a vertex at ``angle``, the move's direction)."""
    phi = angle + 2 * math.pi * np.arange(k) / k
    return np.vstack([mu * np.cos(phi), mu * np.sin(phi), np.ones(k)])


def simulate_states(m: TraySystem, tray: TrayKind, accel: np.ndarray, h: float, direction: np.ndarray,
                    start: TrayStart = REST):
    """The states of model ``m`` at the knots of the input ``accel`` (n,) on intervals of ``h`` s
    along the unit ``direction`` (world xy) from ``start``, with the NLP's own RK4 interval;
    ``None`` for a static tray (it does not move)."""
    from .model import simulate_model

    d3 = np.array([direction[0], direction[1], 0.0])
    return None if tray == TrayKind.STATIC else simulate_model(m, accel, h, d3, SUBSTEPS, start)


def pyramid_margins(m: TraySystem, tray: TrayKind, accel: np.ndarray, h: float, direction: np.ndarray,
                    zs: np.ndarray | None = None, start: TrayStart = REST) -> np.ndarray:
    """The largest ``s_req`` (N) the NLP's contact rows admit at each of the ``2 n`` evaluation
    points of the input ``accel`` (n,) on intervals of ``h`` s along the unit ``direction``
    (world xy) on model ``m``: per point the LP ``max s`` over generator weights ``lambda >= 0``
    and tensions ``>= 0`` meeting the object's wrench and the rope balance (``-inf`` where none
    do).  ``zs``: the states at the knots (:func:`simulate_states`; simulated here from ``start``
    if not given)."""
    from scipy.optimize import linprog

    from .model import demand, eval_points

    geom = geometry(m, tray)
    nc, na = geom.n_c, geom.n_a
    d3 = np.array([direction[0], direction[1], 0.0])
    if zs is None:
        zs = simulate_states(m, tray, accel, h, direction, start)
    v = np.concatenate([[0.0], np.cumsum(accel) * h])
    at = demand(m, tray)
    E = edges(m.mu, math.atan2(direction[1], direction[0]))
    K = np.asarray(geom.contact_map, float)
    # columns: weights (FACETS nc), tensions (na), s
    rows_c = np.hstack([K @ np.kron(np.eye(nc), E), np.zeros((6, na)), (K @ np.tile([0.0, 0.0, 1.0 / m.mu], nc))[:, None]])
    A = rows_c if not na else np.vstack([rows_c, np.hstack([np.zeros((3, FACETS * nc)),
                                                            np.asarray(geom.rope_directions, float), np.zeros((3, 1))])])
    c = np.zeros(A.shape[1])
    c[-1] = -1.0
    bounds = [(0, None)] * (FACETS * nc + na) + [(None, None)]
    out = []
    for z, rd, u in eval_points(zs, v, accel, d3):
        w_obj, w_tot = at(z, rd, u)
        b = np.concatenate([np.ravel(w_obj)] + ([np.ravel(w_tot)[3:6]] if na else []))
        res = linprog(c, A_eq=A, b_eq=b, bounds=bounds, method="highs")
        out.append(-res.fun if res.status == 0 else (np.inf if res.status == 3 else -np.inf))
    return np.array(out)


def rest_residual(m: TraySystem, z_end: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """The rest rows of ``m`` on arrival (``|d . C c|`` m, ``|(z x d) . C omega|`` rad/s) at the
    state ``z_end`` on arrival (the last of :func:`simulate_states`)."""
    d3 = np.array([direction[0], direction[1], 0.0])
    return np.abs(np.asarray(_rest_fn(m, d3)(z_end), float).ravel())


def _contact_fn(m: TraySystem, tray: TrayKind, d3: np.ndarray, angle: float) -> tuple[ca.Function, int]:
    """``[z (12; hanging only), v, a, s_req, weights] -> wrench residuals`` (6 object rows, N m / N;
    3 rope rows on a hanging tray) and the number of weights."""
    geom = geometry(m, tray)
    nc, na = geom.n_c, geom.n_a
    static = tray == TrayKind.STATIC
    E = edges(m.mu, angle)
    nw = FACETS * nc + na
    nz = 0 if static else 12
    y = ca.SX.sym("y", nz + 3 + nw)
    v, a, s = y[nz], y[nz + 1], y[nz + 2]
    lam = y[nz + 3:nz + 3 + FACETS * nc]
    C = ca.SX.eye(3) if static else ca.reshape(y[:9], 3, 3)
    w = ca.SX.zeros(3) if static else y[9:12]
    fn = contact_demand(m.tray_body, m.object_body, rigidly_held=static)
    _, _, w_obj, w_tot = fn(C, w, C.T @ (v * ca.DM(d3)), a * ca.DM(d3))
    shift = ca.DM([0.0, 0.0, 1.0 / m.mu])
    fc = ca.vertcat(*[ca.DM(E) @ lam[FACETS * i:FACETS * (i + 1)] + s * shift for i in range(nc)])
    rows = [ca.DM(geom.contact_map) @ fc - w_obj]
    if na:
        rows.append(ca.DM(geom.rope_directions) @ y[nz + 3 + FACETS * nc:] - w_tot[3:6])
    return ca.Function("contact", [y], [ca.vertcat(*rows)]), nw


def _jerk_fn(j_max: float, n: int) -> ca.Function:
    y = ca.SX.sym("y", 3)  # a_prev, a_next, T
    da, lim = y[1] - y[0], j_max * y[2] / n
    return ca.Function("jerk", [y], [ca.vertcat(da - lim, da + lim)])


def _rest_fn(m: TraySystem, d3: np.ndarray) -> ca.Function:
    """On arrival, in the plane of the move: the combined CoM below the pivot along ``d`` and no
    swing rate about ``z x d``.  (Across the move the straight-line input cannot steer the swing:
    constraining it too would make the constraints dependent; the replay checks it.)"""
    z = ca.SX.sym("z", 12)
    C = ca.reshape(z[:9], 3, 3)
    c = ca.DM(m.combined_body.c)
    across = ca.DM([-d3[1], d3[0], 0.0])
    return ca.Function("rest", [z], [ca.vertcat(ca.dot(ca.DM(d3), C @ c), ca.dot(across, C @ z[9:12]))])


#: relative difference of equivalent lengths below which two models swing alike (:func:`twins`)
TWIN_TOL = 1e-9


def swing_node(m: TraySystem, nominal: TraySystem, d3: np.ndarray) -> float:
    """``l_eq(m) / l_eq(nominal) - 1`` (dimensionless): how much longer ``m``'s equivalent
    pendulum is for a swing along ``d3`` (:func:`~traydesign.planner.bounds.equivalent_length`);
    the node of ``m`` in :func:`divided_rest_fn`."""
    return equivalent_length(m, d3) / equivalent_length(nominal, d3) - 1.0


def planar(m: TraySystem, d3: np.ndarray) -> bool:
    """Whether a swing of ``m`` driven along ``d3`` stays in the plane of the move: the swing
    axis ``z x d`` is a principal axis of the combined inertia about the pivot and the CoM has no
    component along it (body frame = world frame at rest, up to the rest tilt about that axis)."""
    body = m.combined_body
    axis = np.cross([0.0, 0.0, 1.0], d3)
    Ia = body.inertia_pivot @ axis
    scale = float(np.linalg.norm(body.inertia_pivot))
    return bool(np.linalg.norm(Ia - (axis @ Ia) * axis) <= 1e-12 * scale
                and abs(float(axis @ body.c)) <= 1e-12 * float(np.linalg.norm(body.c)))


def same_node(m: TraySystem, other: TraySystem, nominal: TraySystem, d3: np.ndarray) -> bool:
    """Whether ``m`` and ``other`` have the same :func:`swing_node` (within :data:`TWIN_TOL`)."""
    return abs(swing_node(m, nominal, d3) - swing_node(other, nominal, d3)) <= TWIN_TOL


def twins(m: TraySystem, other: TraySystem, nominal: TraySystem, d3: np.ndarray) -> bool:
    """Whether ``m`` and ``other`` swing alike along ``d3``: both planar (:func:`planar`) with the
    same node (:func:`same_node`).  A planar swing obeys ``theta'' = -(g sin theta + a cos theta)
    / l_eq`` whatever the rest tilt, so such models make the same rest rows: the object displaced
    ahead of and behind the nominal position by the same distance, exactly."""
    return planar(m, d3) and planar(other, d3) and same_node(m, other, nominal, d3)


def divided_rest_fn(models: list[TraySystem], d3: np.ndarray) -> ca.Function:
    """``[z_0, ..., z_j] (12 (j + 1)) -> r[nu_0, ..., nu_j]`` (2): the Newton divided difference
    of the rest rows (:func:`_rest_fn`) of ``models`` at their arrival states, over their nodes
    ``nu`` (:func:`swing_node` from the first).  Rows ``j = 0, 1, ...`` vanish together if and
    only if every model's own rows do (the map is triangular with a nonzero diagonal), but they
    stay independent where the models swing almost alike: the first difference is the rows'
    sensitivity to the pendulum's length, the second its curvature.  ``ValueError`` if two nodes
    coincide (:data:`TWIN_TOL`)."""
    nu = [swing_node(m, models[0], d3) for m in models]
    zs = [ca.SX.sym(f"z{k}", 12) for k in range(len(models))]
    out = ca.SX.zeros(2)
    for k, (m, z) in enumerate(zip(models, zs)):
        gaps = [nu[k] - nu[j] for j in range(len(models)) if j != k]
        if any(abs(g) <= TWIN_TOL for g in gaps):
            raise ValueError("divided rest rows: two models swing alike along the move")
        out = out + _rest_fn(m, d3)(z) / math.prod(gaps)
    return ca.Function(f"rest_divided_{len(models)}", [ca.vertcat(*zs)], [out])


def banded(m: TraySystem, nominal: TraySystem, direction: np.ndarray) -> bool:
    """Whether ``m``'s rest rows are the band :data:`REST_TOL`: its object is displaced from
    ``nominal``'s across the line of the move along the unit ``direction`` (world xy = body xy at
    rest), or by at most :data:`NEAR_OFFSET` in any direction (not at all: the nominal model)."""
    off = np.array([m.obj.offset_x - nominal.obj.offset_x, m.obj.offset_y - nominal.obj.offset_y])
    across = abs(float(off @ np.array([-direction[1], direction[0]]))) > 1e-12
    near = 0.0 < float(np.linalg.norm(off)) <= NEAR_OFFSET * (1 + 1e-9)
    return across or near


def _mirrors(models: list[TraySystem], direction: np.ndarray) -> list[bool]:
    """Whether each model gets the rest rows: the mirror image of an earlier model across the
    line of the move swings exactly like it along the move (its rows would repeat that model's)."""
    seen, out = [], []
    for m in models:
        off = np.array([m.obj.offset_x, m.obj.offset_y])
        mirror = float(off @ direction) * np.asarray(direction) * 2 - off
        out.append(not any(np.allclose(mirror, o, atol=1e-12) for o in seen))
        seen.append(off)
    return out


class TransportNLP:
    """The NLP for ``models`` sharing one input on ``n`` intervals: free final time, or a fixed
    ``period`` (the smoothest input on that grid).  Built once; :meth:`solve` may be called
    again with other margins, bounds on ``T`` and warm starts.  Every model starts from ``start``
    (its own hanging rest by default) with the pivot at rest.  ``relaxed_rest``: the band
    :data:`REST_TOL` on arrival for every model (a relaxation of the problem: its optimum is a
    lower estimate of the exact one's, e.g. where a grid search starts).  ``rest_rows``: how the
    exact rest rows are written (:class:`~traydesign.planner.model.RestRows`).  ``elastic``: the
    elastic grid problem (the largest margin up to the required one, see the module doc)."""

    def __init__(self, models: list[TraySystem], tray: TrayKind, distance: float, direction: np.ndarray, n: int,
                 a_max: float, j_max: float | None, v_max: float | None, period: float | None,
                 ipopt: dict | None = None, relaxed_rest: bool = False, start: TrayStart = REST,
                 rest_rows: RestRows = RestRows.DIVIDED, elastic: bool = False):
        tray = TrayKind(tray)
        if elastic and period is None:
            raise ValueError("elastic: only a grid problem (a period) has an elastic form")
        self.models, self.tray, self.n, self.period, self.elastic = models, tray, n, period, elastic
        self.distance, self.direction = float(distance), np.asarray(direction, float)
        d3 = np.array([direction[0], direction[1], 0.0])
        angle = math.atan2(direction[1], direction[0])
        static = tray == TrayKind.STATIC
        # layout
        k = 3
        A = np.arange(k, k + n); k += n
        P = np.arange(k, k + n + 1); k += n + 1
        V = np.arange(k, k + n + 1); k += n + 1
        Zs, Ws, cfns = [], [], []
        for m in models:
            cfn, nw = _contact_fn(m, tray, d3, angle)
            cfns.append(cfn)
            if static:
                Zs.append(None)
            else:
                Zs.append(np.arange(k, k + 12 * (n + 1)).reshape(n + 1, 12)); k += 12 * (n + 1)
            Ws.append(np.arange(k, k + nw * 2 * n).reshape(2 * n, nw)); k += nw * 2 * n
        L = self.layout = Layout(0, 1, 2, A, P, V, Zs, Ws, k)
        nlp = self.nlp = BlockNLP(k)
        Tcol = np.full(n, L.T)
        nlp.add(_kinematics_fn(n), np.column_stack([P[:-1], P[1:], V[:-1], V[1:], A, Tcol]))
        # evaluation points: interval starts (state k, speed k), then ends (state k + 1, speed k + 1)
        node = np.concatenate([np.arange(n), np.arange(1, n + 1)])
        inp = np.concatenate([np.arange(n), np.arange(n)])
        self.rest_rows: list[slice] = []
        dyn = dynamics_fn()
        exact = []  # (model, its arrival state's columns) with exact rest rows
        for m, Z, W, cfn, rest in zip(models, Zs, Ws, cfns, _mirrors(models, self.direction)):
            if Z is not None:
                nlp.add(dyn, np.column_stack([Z[:-1], Z[1:], A, Tcol]), dynamics_params(m, d3, n), compiled=True)
            cols = ([] if Z is None else [Z[node]]) + [V[node][:, None], A[inp][:, None],
                                                         np.full((2 * n, 1), L.s_req), W]
            nlp.add(cfn, np.hstack(cols))
            if Z is not None and rest:
                if relaxed_rest or banded(m, models[0], self.direction):
                    self.rest_rows.append(nlp.add(_rest_fn(m, d3), Z[-1][None, :]))
                elif rest_rows == RestRows.PER_MODEL:
                    nlp.add(_rest_fn(m, d3), Z[-1][None, :])
                else:
                    # a twin's rows would repeat its model's: none; a node shared out of the plane of
                    # the move (the nominal object off its line): the model's own rows
                    match = next((e for e, _ in exact if same_node(m, e, models[0], d3)), None)
                    if match is None:
                        exact.append((m, Z[-1]))
                    elif not twins(m, match, models[0], d3):
                        nlp.add(_rest_fn(m, d3), Z[-1][None, :])
        self.divided_models = [m for m, _ in exact]
        for j in range(len(exact)):
            nlp.add(divided_rest_fn(self.divided_models[:j + 1], d3),
                    np.concatenate([z for _, z in exact[:j + 1]])[None, :])
        self.jerk_rows = None
        if j_max is not None:
            ext = np.concatenate([[L.zero], A, [L.zero]])
            self.jerk_rows = nlp.add(_jerk_fn(j_max, n), np.column_stack([ext[:-1], ext[1:], np.full(n + 1, L.T)]))
        # objective
        if period is None:
            nlp.c[L.T] = 1.0
        elif elastic:
            nlp.c[L.s_req] = -ELASTIC_WEIGHT
        else:
            ext = np.concatenate([[L.zero], A, [L.zero]])
            # sum of (a_{k+1} - a_k)^2: every a twice on the diagonal (the zero pads are fixed), -2 a_k a_{k+1}
            nlp.add_quadratic(ext, ext, np.full(n + 2, 2.0))
            nlp.add_quadratic(ext[:-1], ext[1:], np.full(n + 1, -2.0))
        allw = np.concatenate([W.ravel() for W in Ws])
        nlp.add_quadratic(allw, allw, np.full(len(allw), FORCE_WEIGHT))
        self.static = static
        # bounds
        inf = np.inf
        lbx, ubx = np.full(k, -inf), np.full(k, inf)
        lbx[A], ubx[A] = -a_max, a_max
        if v_max is not None:
            lbx[V], ubx[V] = -v_max, v_max
        lbx[L.zero] = ubx[L.zero] = 0.0
        lbx[[P[0], V[0], V[-1]]] = ubx[[P[0], V[0], V[-1]]] = 0.0
        lbx[P[-1]] = ubx[P[-1]] = self.distance
        for m, Z, W in zip(models, Zs, Ws):
            lbx[W.ravel()] = 0.0
            if Z is not None:
                lbx[Z[0]] = ubx[Z[0]] = start.state(m)
        self.lbx, self.ubx = lbx, ubx
        lbg, ubg = np.zeros(nlp.n_g), np.zeros(nlp.n_g)
        if self.jerk_rows is not None:
            r = np.arange(self.jerk_rows.start, self.jerk_rows.stop)
            lbg[r[0::2]], ubg[r[1::2]] = -inf, inf
        for r in self.rest_rows:
            lbg[r], ubg[r] = -REST_TOL, REST_TOL
        self.lbg, self.ubg = lbg, ubg
        self.solver = nlp.solver(ipopt or {})

    def bounds(self, margin: float, T_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        lbx[self.layout.s_req] = ELASTIC_FLOOR if self.elastic else margin
        ubx[self.layout.s_req] = margin
        lbx[self.layout.T], ubx[self.layout.T] = T_range
        return lbx, ubx

    def solve(self, x0: np.ndarray, margin: float, T_range: tuple[float, float], lam_g0=None, lam_x0=None):
        """One IPOPT solve from ``x0`` (and the multipliers, if given); returns the solver's output
        dict and its stats."""
        lbx, ubx = self.bounds(margin, T_range)
        args = {"x0": np.clip(x0, lbx, ubx), "lbx": lbx, "ubx": ubx, "lbg": self.lbg, "ubg": self.ubg}
        if lam_g0 is not None:
            args.update(lam_g0=lam_g0, lam_x0=lam_x0)
        out = self.solver(**args)
        return {key: np.asarray(val).ravel() for key, val in out.items()}, self.solver.stats()

    def initial_point(self, accel: np.ndarray, T: float, states: list, forces: list, margin: float) -> np.ndarray:
        """``x0`` from an input ``accel`` (n,) of duration ``T``, each model's simulated nodes
        ``states`` ((n + 1, 12) or None) and contact forces ``forces`` ((2 n, 3 n_c + n_a), body
        frame, N, e.g. the contact SOCP's at the evaluation points), turned into generator weights."""
        L, n = self.layout, self.n
        x = np.zeros(self.layout.n_x)
        h = T / n
        accel = np.asarray(accel, float)
        v = np.concatenate([[0.0], np.cumsum(accel) * h])
        p = np.concatenate([[0.0], np.cumsum(v[:-1] * h + 0.5 * accel * h * h)])
        x[L.T], x[L.s_req], x[L.A], x[L.P], x[L.V] = T, margin, accel, p, v
        angle = math.atan2(self.direction[1], self.direction[0])
        for m, Z, W, zs, F in zip(self.models, L.Z, L.W, states, forces):
            if Z is not None:
                x[Z] = zs
            x[W] = force_weights(F, m.mu, angle, margin, geometry(m, self.tray).n_c)
        return x

    def unpack(self, x: np.ndarray) -> dict:
        """The solution's pieces: ``T``, ``accel`` (n,), ``states`` per model ((n + 1, 12) or None)
        and the margin ``s_req`` (N) its rows keep."""
        L = self.layout
        return {"T": float(x[L.T]), "accel": x[L.A].copy(), "s_req": float(x[L.s_req]),
                "states": [None if Z is None else x[Z] for Z in L.Z]}


def force_weights(F: np.ndarray, mu: float, angle: float, margin: float, n_c: int, k: int = FACETS) -> np.ndarray:
    """Generator weights (points, k n_c + n_a) of the forces ``F`` (points, 3 n_c + n_a; body
    frame, N): each contact force less the margin's normal shift ``(s / mu) e_z`` as a combination
    of the pyramid's centre and the two edges around its tangential direction (pulled onto the
    pyramid if it lies outside it, raised to zero load if it pulls); tensions as they are."""
    F = np.asarray(F, float)
    out = np.zeros((len(F), k * n_c + F.shape[1] - 3 * n_c))
    out[:, k * n_c:] = np.maximum(F[:, 3 * n_c:], 0.0)
    sector = 2 * math.pi / k
    for i in range(n_c):
        f = F[:, 3 * i:3 * i + 3]
        fz = np.maximum(f[:, 2] - margin / mu, 0.0)
        t = np.divide(f[:, :2], (mu * fz)[:, None], out=np.zeros((len(F), 2)), where=fz[:, None] > 0)
        th = np.mod(np.arctan2(t[:, 1], t[:, 0]) - angle, 2 * math.pi)
        j = np.minimum((th // sector).astype(int), k - 1)
        a0, a1 = angle + j * sector, angle + (j + 1) * sector
        det = np.cos(a0) * np.sin(a1) - np.sin(a0) * np.cos(a1)
        beta = (t[:, 0] * np.sin(a1) - t[:, 1] * np.cos(a1)) / det
        gamma = (np.cos(a0) * t[:, 1] - np.sin(a0) * t[:, 0]) / det
        beta, gamma = np.maximum(beta, 0.0), np.maximum(gamma, 0.0)
        scale = np.maximum(beta + gamma, 1.0)
        beta, gamma = beta / scale, gamma / scale
        lam = np.repeat(((1.0 - beta - gamma) / k)[:, None], k, axis=1)
        rows = np.arange(len(F))
        lam[rows, j] += beta
        lam[rows, (j + 1) % k] += gamma
        out[:, k * i:k * (i + 1)] = lam * fz[:, None]
    return out
