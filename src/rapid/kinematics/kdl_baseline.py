"""The iterative baseline: KDL's Newton-Raphson IK over the same 7-DoF chain, in two backends.

`OrocosKdlSolver` runs the real Orocos KDL (C++, `PyKDL`, Debian's `python3-pykdl`, which `make setup`
installs and links into the venv); `KdlNrJlSolver` re-implements the same algorithm in Python so the
baseline also runs where KDL is not installed. Both are `ChainIkSolverPos_NR_JL` with
`ChainIkSolverVel_pinv` (the solver behind MoveIt's KDL plugin) and KDL's defaults:

    q = q_init
    repeat at most maxiter (100) times:
        f = FK(q);  dx = diff(f, goal)        # twist [dp; rotvec(R_goal R^T)] in the base frame
        if |dx_i| < eps (1e-6) for all six components: converged
        dq = pinv_svd(J(q), eps_svd = 1e-5) dx    # singular values below 1e-5 dropped
        q = clamp(q + dq, q_min, q_max)           # joint limits (the "_JL")

`J` is the geometric Jacobian at the TCP in `world` (KDL's `ChainJntToJacSolver` with the reference
point at the tip, expressed in the base). With restarts (`solve_restarts`) the first seed is the
current configuration and the others are uniform within the joint limits, as MoveIt does; it stops
at the first converged solution that also passes `accept` (the same validity filters as the
analytical solver), else it reports failure. Only the NR attempts are timed: the `accept` / `score`
checks run outside the clock, so the baseline gets its filters for free (our numpy filter costs more
than a C++ NR solve, and counting it would flatter the closed form).

The C++ library is the reference: from the same seed the Python re-implementation converges on the
same goals to the same configuration (a test checks this), only several times slower. The Python loop
works on Python floats (FK, Jacobian, twist) and calls numpy only for the 6 x 7 SVD: numpy
call overhead would dominate at this size, and the benchmark's 1000 poses x 50 seeds must run in
minutes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.errors import KinematicsError

__all__ = [
    "KdlNrJlSolver",
    "OrocosKdlSolver",
    "KdlResult",
    "KDL_EPS",
    "KDL_MAXITER",
    "KDL_PINV_EPS",
    "KDL_BACKENDS",
    "orocos_kdl_available",
    "make_kdl_solver",
]

KDL_EPS = 1e-6
"""`ChainIkSolverPos_NR_JL` default tolerance on every twist component [m, rad]."""
KDL_MAXITER = 100
"""`ChainIkSolverPos_NR_JL` default iteration cap."""
KDL_PINV_EPS = 1e-5
"""`ChainIkSolverVel_pinv` default singular-value threshold."""


@dataclass(frozen=True)
class KdlResult:
    """Outcome of one (possibly restarted) NR_JL solve.

    Attributes:
        q: `(7,)` final configuration of the accepted attempt, else of the last attempt.
        success: converged and accepted.
        converged: some attempt converged (accepted or not).
        iterations: NR iterations over all attempts (None: the C++ solver does not report them).
        attempts: seeds tried.
        time_s: wall time of the NR attempts [s] (the accept / score checks are not counted).
    """

    q: np.ndarray
    success: bool
    converged: bool
    iterations: int | None
    attempts: int
    time_s: float


def _rotvec(R: list[list[float]]) -> tuple[float, float, float]:
    """Rotation vector (axis * angle) of a 3x3 rotation, as KDL's `Rotation::GetRot`."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    ca = 0.5 * (r00 + r11 + r22 - 1.0)
    ax, ay, az = r21 - r12, r02 - r20, r10 - r01
    s2 = math.sqrt(ax * ax + ay * ay + az * az)  # = 2 sin(angle)
    if ca > 1.0:
        ca = 1.0
    elif ca < -1.0:
        ca = -1.0
    angle = math.atan2(0.5 * s2, ca)
    if s2 > 1e-12:
        k = angle / s2
        return ax * k, ay * k, az * k
    if ca > 0.0:  # identity
        return 0.0, 0.0, 0.0
    # angle ~ pi: axis from the diagonal
    x = math.sqrt(max((r00 + 1.0) * 0.5, 0.0))
    y = math.sqrt(max((r11 + 1.0) * 0.5, 0.0))
    z = math.sqrt(max((r22 + 1.0) * 0.5, 0.0))
    if x >= y and x >= z:
        y = math.copysign(y, r01)
        z = math.copysign(z, r02)
    elif y >= z:
        x = math.copysign(x, r01)
        z = math.copysign(z, r12)
    else:
        x = math.copysign(x, r02)
        y = math.copysign(y, r12)
    return x * math.pi, y * math.pi, z * math.pi


class _RestartingSolver:
    """Seeds, restarts and best-of-seeds shared by both backends (they differ only in `solve`)."""

    spec: CellSpec

    def solve(
        self, T_world_tcp: np.ndarray, q_init: np.ndarray
    ) -> tuple[np.ndarray, bool, int | None]:
        raise NotImplementedError

    def _seeds(
        self, q_current: np.ndarray, seeds: int, rng: np.random.Generator | None
    ) -> Iterator[np.ndarray]:
        """`q_current`, then `seeds - 1` configurations uniform within the joint limits."""
        if seeds < 1:
            raise KinematicsError(f"seeds must be >= 1, got {seeds}")
        if seeds > 1 and rng is None:
            raise KinematicsError("random restarts need an rng (np.random.default_rng(seed))")
        yield np.asarray(q_current, dtype=float)
        for _ in range(seeds - 1):
            yield rng.uniform(self.spec.q_lower, self.spec.q_upper)

    def _attempts(
        self,
        T_world_tcp: np.ndarray,
        q_current: np.ndarray,
        seeds: int,
        rng: np.random.Generator | None,
        tally: _Tally,
    ) -> Iterator[tuple[int, np.ndarray, bool]]:
        """`(k, q, converged)` per seed; `tally` adds up the time of the solves only, so what
        the caller does between attempts (the filter checks) is not counted."""
        clock = time.perf_counter
        for k, seed in enumerate(self._seeds(q_current, seeds, rng)):
            t0 = clock()
            q, conv, it = self.solve(T_world_tcp, seed)
            tally.spent_s += clock() - t0
            tally.iterations = (
                None if it is None or tally.iterations is None else tally.iterations + it
            )
            tally.converged |= conv
            yield k, q, conv

    def solve_restarts(
        self,
        T_world_tcp: np.ndarray,
        q_current: np.ndarray,
        seeds: int = 1,
        rng: np.random.Generator | None = None,
        accept: Callable[[np.ndarray], bool] | None = None,
    ) -> KdlResult:
        """Up to `seeds` attempts: `q_current` first, then uniform random seeds within limits.

        Stops at the first converged solution that `accept` (default: any) passes. `time_s`
        counts the attempts only, not `accept`.
        """
        tally = _Tally()
        q = np.asarray(q_current, dtype=float)
        for k, q, conv in self._attempts(T_world_tcp, q_current, seeds, rng, tally):
            if conv and (accept is None or accept(q)):
                return KdlResult(q, True, True, tally.iterations, k + 1, tally.spent_s)
        return KdlResult(q, False, tally.converged, tally.iterations, seeds, tally.spent_s)

    def solve_best(
        self,
        T_world_tcp: np.ndarray,
        q_current: np.ndarray,
        seeds: int,
        rng: np.random.Generator,
        score: Callable[[np.ndarray], float | None],
    ) -> KdlResult:
        """All `seeds` attempts (`q_current` first, then uniform within limits); the converged
        solution with the lowest `score` wins (`None`: rejected by the filters).

        This is the iterative answer to "which configuration is best", the question the closed
        form answers by enumeration: like TRAC-IK's `Distance` mode it keeps solving after the
        first success, because one converged seed says nothing about the configurations it missed.
        `time_s` counts the attempts only, not `score`.
        """
        tally = _Tally()
        best_q, best_score = np.asarray(q_current, dtype=float), math.inf
        for _, q, conv in self._attempts(T_world_tcp, q_current, seeds, rng, tally):
            value = score(q) if conv else None
            if value is not None and value < best_score:
                best_q, best_score = q, value
        return KdlResult(
            best_q, math.isfinite(best_score), tally.converged, tally.iterations, seeds,
            tally.spent_s,
        )  # fmt: skip


@dataclass
class _Tally:
    """What the attempts of one restarted solve add up to."""

    spent_s: float = 0.0
    iterations: int | None = 0
    converged: bool = False


class KdlNrJlSolver(_RestartingSolver):
    """KDL-equivalent NR_JL position IK on the cell's 7-DoF chain (see the module docstring).

    Args:
        spec: the cell.
        eps: convergence tolerance per twist component (KDL default 1e-6).
        maxiter: iteration cap per attempt (KDL default 100).
        pinv_eps: singular-value cut-off of the velocity solver (KDL default 1e-5).
    """

    def __init__(
        self,
        spec: CellSpec,
        eps: float = KDL_EPS,
        maxiter: int = KDL_MAXITER,
        pinv_eps: float = KDL_PINV_EPS,
    ):
        if not eps > 0 or maxiter < 1 or not pinv_eps > 0:
            raise KinematicsError(
                f"need eps > 0, maxiter >= 1, pinv_eps > 0; got {eps}, {maxiter}, {pinv_eps}"
            )
        self.spec = spec
        self.eps, self.maxiter, self.pinv_eps = float(eps), int(maxiter), float(pinv_eps)
        self.q_min = spec.q_lower.tolist()
        self.q_max = spec.q_upper.tolist()
        T_wb0 = spec.T_world_gantry(0.0) @ spec.T_gantry_urbase()
        self._Twb0 = T_wb0[:3].tolist()
        axis = spec.gantry.origin.matrix()[:3, :3] @ spec.gantry.axis.array()
        self._axis = axis.tolist()
        self._dh = [(row.d, row.a, math.cos(row.alpha), math.sin(row.alpha)) for row in spec.arm.dh]
        self._Ttcp = spec.T_tool0_tcp()[:3].tolist()

    def _fk_jac(self, q: list[float]) -> tuple[list[list[float]], list[float], list[list[float]]]:
        """R_world_tcp, p_world_tcp and the 6 x 7 Jacobian (rows of 7) at the TCP, in world."""
        (a00, a01, a02, a03), (a10, a11, a12, a13), (a20, a21, a22, a23) = self._Twb0
        ax, ay, az = self._axis
        q0 = q[0]
        a03 += q0 * ax
        a13 += q0 * ay
        a23 += q0 * az
        zs = []
        ps = []
        for i in range(6):
            d, a, ca, sa = self._dh[i]
            zs.append((a02, a12, a22))
            ps.append((a03, a13, a23))
            ct, st = math.cos(q[i + 1]), math.sin(q[i + 1])
            # T = A @ [[ct, -st ca, st sa, a ct], [st, ct ca, -ct sa, a st], [0, sa, ca, d]]
            b00, b01, b02 = (
                a00 * ct + a01 * st,
                -a00 * st * ca + a01 * ct * ca + a02 * sa,
                (a00 * st * sa - a01 * ct * sa + a02 * ca),
            )
            b10, b11, b12 = (
                a10 * ct + a11 * st,
                -a10 * st * ca + a11 * ct * ca + a12 * sa,
                (a10 * st * sa - a11 * ct * sa + a12 * ca),
            )
            b20, b21, b22 = (
                a20 * ct + a21 * st,
                -a20 * st * ca + a21 * ct * ca + a22 * sa,
                (a20 * st * sa - a21 * ct * sa + a22 * ca),
            )
            a03 += a * b00 + d * a02
            a13 += a * b10 + d * a12
            a23 += a * b20 + d * a22
            a00, a01, a02, a10, a11, a12, a20, a21, a22 = (
                b00,
                b01,
                b02,
                b10,
                b11,
                b12,
                b20,
                b21,
                b22,
            )
        # tool0 -> tcp
        (t00, t01, t02, t03), (t10, t11, t12, t13), (t20, t21, t22, t23) = self._Ttcp
        R = [
            [a00 * t00 + a01 * t10 + a02 * t20, a00 * t01 + a01 * t11 + a02 * t21, a00 * t02 + a01 * t12 + a02 * t22],
            [a10 * t00 + a11 * t10 + a12 * t20, a10 * t01 + a11 * t11 + a12 * t21, a10 * t02 + a11 * t12 + a12 * t22],
            [a20 * t00 + a21 * t10 + a22 * t20, a20 * t01 + a21 * t11 + a22 * t21, a20 * t02 + a21 * t12 + a22 * t22],
        ]  # fmt: skip
        px = a00 * t03 + a01 * t13 + a02 * t23 + a03
        py = a10 * t03 + a11 * t13 + a12 * t23 + a13
        pz = a20 * t03 + a21 * t13 + a22 * t23 + a23
        J = [[ax], [ay], [az], [0.0], [0.0], [0.0]]
        for (zx, zy, zz), (ox, oy, oz) in zip(zs, ps, strict=True):
            rx, ry, rz = px - ox, py - oy, pz - oz
            J[0].append(zy * rz - zz * ry)
            J[1].append(zz * rx - zx * rz)
            J[2].append(zx * ry - zy * rx)
            J[3].append(zx)
            J[4].append(zy)
            J[5].append(zz)
        return R, [px, py, pz], J

    def fk(self, q: np.ndarray) -> np.ndarray:
        """`T_world_tcp` of this solver's own FK (tests check it against `forward_kinematics`)."""
        R, p, _ = self._fk_jac(list(map(float, q)))
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = p
        return T

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """The 6 x 7 Jacobian at the TCP in world used by the iteration."""
        return np.array(self._fk_jac(list(map(float, q)))[2])

    def solve(self, T_world_tcp: np.ndarray, q_init: np.ndarray) -> tuple[np.ndarray, bool, int]:
        """One NR_JL attempt from `q_init`: `(q, converged, iterations)`."""
        G = np.asarray(T_world_tcp, dtype=float)
        Rg = G[:3, :3].tolist()
        gx, gy, gz = G[:3, 3].tolist()
        q = [float(v) for v in q_init]
        qmin, qmax, eps = self.q_min, self.q_max, self.eps
        svd, pinv_eps = np.linalg.svd, self.pinv_eps
        for it in range(self.maxiter):
            R, (px, py, pz), J = self._fk_jac(q)
            # KDL diff(f, goal): rotation part = rotvec(R_goal R^T) in the base frame
            E = [
                [Rg[i][0] * R[j][0] + Rg[i][1] * R[j][1] + Rg[i][2] * R[j][2] for j in range(3)]
                for i in range(3)
            ]
            wx, wy, wz = _rotvec(E)
            dx = (gx - px, gy - py, gz - pz, wx, wy, wz)
            if max(abs(dx[0]), abs(dx[1]), abs(dx[2]), abs(wx), abs(wy), abs(wz)) < eps:
                return np.array(q), True, it
            U, S, Vt = svd(np.array(J), full_matrices=False)
            Sinv = np.where(pinv_eps > S, 0.0, 1.0 / np.where(pinv_eps > S, 1.0, S))
            dq = (Vt.T * Sinv) @ (U.T @ np.array(dx))
            for j, v in enumerate(dq.tolist()):
                x = q[j] + v
                q[j] = qmin[j] if x < qmin[j] else (qmax[j] if x > qmax[j] else x)
        return np.array(q), False, self.maxiter


def orocos_kdl_available() -> bool:
    """Whether the Orocos KDL Python binding (`PyKDL`) imports."""
    try:
        import PyKDL  # noqa: F401
    except ImportError:
        return False
    return True


class OrocosKdlSolver(_RestartingSolver):
    """The real Orocos KDL `ChainIkSolverPos_NR_JL` (C++) on the cell's 7-DoF chain.

    The chain is built from the spec exactly as `forward_kinematics` reads it: a prismatic segment
    along the gantry axis in `world` ending at the UR base (`T_world_base(0)`), the six DH segments
    (`Frame.DH(a, alpha, d, 0)` after a `RotZ` joint: `Rz(q) Tz(d) Tx(a) Rx(alpha)`), and a fixed
    segment for `tool0 -> tcp`. Each call converts the goal and seed to KDL types and the answer
    back to numpy, inside the timing, as the peers' Python bindings are timed.

    Raises:
        KinematicsError: `PyKDL` is not installed (Debian: `apt install python3-pykdl`, then
            `make setup` links it into the venv).
    """

    def __init__(
        self,
        spec: CellSpec,
        eps: float = KDL_EPS,
        maxiter: int = KDL_MAXITER,
        pinv_eps: float = KDL_PINV_EPS,
    ):
        try:
            import PyKDL as kdl
        except ImportError:
            raise KinematicsError(
                "the Orocos KDL backend needs PyKDL (Debian: apt install python3-pykdl, then "
                "make setup links it into the venv); the 'python' backend runs without it"
            ) from None
        if not eps > 0 or maxiter < 1 or not pinv_eps > 0:
            raise KinematicsError(
                f"need eps > 0, maxiter >= 1, pinv_eps > 0; got {eps}, {maxiter}, {pinv_eps}"
            )
        self.spec = spec
        self.eps, self.maxiter, self.pinv_eps = float(eps), int(maxiter), float(pinv_eps)
        self._kdl = kdl

        def frame(T: np.ndarray):
            return kdl.Frame(
                kdl.Rotation(*np.asarray(T)[:3, :3].ravel().tolist()),
                kdl.Vector(*np.asarray(T)[:3, 3].tolist()),
            )

        T_wb0 = spec.T_world_gantry(0.0) @ spec.T_gantry_urbase()
        axis = spec.gantry.origin.matrix()[:3, :3] @ spec.gantry.axis.array()
        chain = kdl.Chain()
        rail = kdl.Joint(kdl.Vector(0, 0, 0), kdl.Vector(*axis.tolist()), kdl.Joint.TransAxis)
        chain.addSegment(kdl.Segment(rail, frame(T_wb0)))
        for row in spec.arm.dh:
            dh = kdl.Frame.DH(row.a, row.alpha, row.d, 0.0)
            chain.addSegment(kdl.Segment(kdl.Joint(kdl.Joint.RotZ), dh))
        chain.addSegment(kdl.Segment(kdl.Joint(kdl.Joint.Fixed), frame(spec.T_tool0_tcp())))
        self._chain = chain
        self._fk = kdl.ChainFkSolverPos_recursive(chain)
        self._vel = kdl.ChainIkSolverVel_pinv(chain, self.pinv_eps)
        self._ik = kdl.ChainIkSolverPos_NR_JL(
            chain, self._joints(spec.q_lower), self._joints(spec.q_upper), self._fk, self._vel,
            self.maxiter, self.eps,
        )  # fmt: skip
        self._out = kdl.JntArray(7)

    def _joints(self, q: np.ndarray):
        a = self._kdl.JntArray(7)
        for i, v in enumerate(np.asarray(q, dtype=float).tolist()):
            a[i] = v
        return a

    def fk(self, q: np.ndarray) -> np.ndarray:
        """`T_world_tcp` of KDL's own FK (tests check it against `forward_kinematics`)."""
        f = self._kdl.Frame()
        self._fk.JntToCart(self._joints(q), f)
        T = np.eye(4)
        for i in range(3):
            for j in range(3):
                T[i, j] = f.M[i, j]
            T[i, 3] = f.p[i]
        return T

    def solve(self, T_world_tcp: np.ndarray, q_init: np.ndarray) -> tuple[np.ndarray, bool, None]:
        """One NR_JL attempt from `q_init`: `(q, converged, None)` (KDL reports no count)."""
        kdl = self._kdl
        G = np.asarray(T_world_tcp, dtype=float)
        goal = kdl.Frame(kdl.Rotation(*G[:3, :3].ravel().tolist()), kdl.Vector(*G[:3, 3].tolist()))
        out = self._out
        rc = self._ik.CartToJnt(self._joints(q_init), goal, out)
        return np.array([out[i] for i in range(7)]), rc >= 0, None


KDL_BACKENDS = ("auto", "orocos", "python")
"""`auto`: Orocos KDL when `PyKDL` imports, else the Python re-implementation."""


def make_kdl_solver(spec: CellSpec, backend: str = "auto") -> KdlNrJlSolver | OrocosKdlSolver:
    """The baseline solver of `backend` (see `KDL_BACKENDS`)."""
    if backend not in KDL_BACKENDS:
        raise KinematicsError(f"unknown KDL backend {backend!r}; choose one of {KDL_BACKENDS}")
    if backend == "orocos" or (backend == "auto" and orocos_kdl_available()):
        return OrocosKdlSolver(spec)
    return KdlNrJlSolver(spec)
