"""The cell's collision model: MuJoCo collision detection on the MJCF built from the `CellSpec`.

`CollisionModel(spec, parts=None, cover=True, margin_m=0.005)` compiles `rapid.cell.mjcf` and answers:

- `in_collision(q)` / `is_free(q)`: any robot geom closer than `margin_m` to the environment (arch,
  table, pack, parts, floor) or to a non-adjacent robot geom (self-collision; adjacent links and
  pairs touching by construction are excluded in the MJCF, see `SELF_COLLISION_EXCLUDES`);
- `contacts(q)`: the offending geom pairs with their signed distances [m];
- `clearance(q)`: the smallest signed distance over every checked pair [m] (negative: penetration),
  from MuJoCo's `mj_geomDistance`;
- `segment_samples(q_a, q_b)` and `segment_free(q_a, q_b)`: the straight joint-space segment
  checked at the model's resolution.

Resolution (continuous guarantee). A robot point p moves at most `sum_j r_j |dq_j|` along a
straight joint-space segment, where r_j bounds p's distance from joint j's axis over the segment (1
for the gantry). Two bounds are used: `lever_arms_m[j]`, valid in every configuration (the largest
distance of any geom point beyond joint j from its anchor, by the triangle inequality along the
chain), and a tighter one per segment, `local_lever_arms`: the actual distance of the geoms beyond
joint j from its axis at the segment's start plus the most the joints beyond j can move them along
the segment (`sum_{k>j} lever_k |dq_k|`; joints before j move p and the axis rigidly, joint j turns
p about it). A segment is sampled so that this sweep is <= `resolution_m` between consecutive
samples, so every configuration on it lies within `resolution_m / 2` (point displacement) of a
checked sample. With the defaults `resolution_m = margin_m = 5 mm`, a segment
whose samples are all free keeps >= 2.5 mm from the environment and >= 0 mm between robot links
everywhere along it, not only at the samples.

Units: m, rad. `q = [gantry_m, j1..j6]`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import mujoco
import numpy as np

from rapid.cell.mjcf import PART_CONTYPE, ROBOT_BODIES, CoverShape, PartGeom, build_cell_mjcf
from rapid.cell.spec import CellSpec
from rapid.errors import KinematicsError

__all__ = ["Contact", "CollisionModel", "DEFAULT_MARGIN_M"]

DEFAULT_MARGIN_M = 0.005
"""Default safety margin: closer than this counts as a collision [m]."""


@dataclass(frozen=True)
class Contact:
    """A pair closer than the margin: geom names and their signed distance [m]."""

    geom1: str
    geom2: str
    distance_m: float


class CollisionModel:
    """Collision queries on the cell (see the module docstring).

    Args:
        spec: the cell.
        parts: plan parts as small primitives (`rapid.cell.mjcf.PartGeom`).
        cover: whether the pack's top cover is in place (a `CoverShape`: its panel and flange).
        margin_m: clearance below which a pair counts as colliding [m].
        resolution_m: largest robot-point displacement between segment samples [m]; defaults to
            `margin_m` (which makes the segment check continuous, see the module docstring), or
            `DEFAULT_MARGIN_M` for a zero margin.
        parts_collide: whether part primitives are obstacles.

    Not thread-safe (one `MjData`); make one per thread.
    """

    def __init__(
        self,
        spec: CellSpec,
        parts: Iterable[PartGeom] | None = None,
        *,
        cover: bool | CoverShape = True,
        margin_m: float = DEFAULT_MARGIN_M,
        resolution_m: float | None = None,
        parts_collide: bool = True,
    ) -> None:
        if not (math.isfinite(margin_m) and margin_m >= 0):
            raise ValueError(f"margin_m must be finite and >= 0, got {margin_m}")
        if resolution_m is None:
            resolution_m = margin_m if margin_m > 0 else DEFAULT_MARGIN_M
        if not (math.isfinite(resolution_m) and resolution_m > 0):
            raise ValueError(f"resolution_m must be finite and > 0, got {resolution_m}")
        self.spec = spec
        self.margin_m = float(margin_m)
        self.resolution_m = float(resolution_m)
        self.xml = build_cell_mjcf(spec, parts, cover=cover)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        m = self.model
        # MuJoCo adds the two geoms' margins for a pair: half each gives `margin_m` per pair.
        m.geom_margin[:] = 0.5 * self.margin_m
        # MuJoCo's midphase (bounding-volume trees of multi-geom bodies) culls pairs by the
        # compiled, margin-free boxes, which would drop pairs closer than the margin but not
        # touching; grow every box by its geom's margin so the margin holds for every pair.
        m.geom_aabb[:, 3:] += 0.5 * self.margin_m
        m.bvh_aabb[:, 3:] += 0.5 * self.margin_m
        if not parts_collide:
            m.geom_contype[m.geom_contype == PART_CONTYPE] = 0
        self.data = mujoco.MjData(m)
        self._q_lower = spec.q_lower
        self._q_upper = spec.q_upper
        self._tcp_body = m.body("tcp").id
        self._robot_bodies = {m.body(name).id for name in ROBOT_BODIES}
        self._pairs = self._candidate_pairs()
        self.lever_arms_m = self._lever_arms()
        self._robot_geoms = np.flatnonzero(np.isin(m.geom_bodyid, list(self._robot_bodies)))
        # beyond[j, g]: robot geom g moves with joint j (lies in the subtree of joint j's body).
        beyond = np.zeros((m.njnt, len(self._robot_geoms)), dtype=bool)
        for j in range(m.njnt):
            b0 = int(m.jnt_bodyid[j])
            for i, g in enumerate(self._robot_geoms):
                b = int(m.geom_bodyid[g])
                while b > 0 and b != b0:
                    b = int(m.body_parentid[b])
                beyond[j, i] = b == b0
        self._beyond = beyond
        self._rbound = m.geom_rbound[self._robot_geoms].copy()
        self._hinge = m.jnt_type != mujoco.mjtJoint.mjJNT_SLIDE
        # tail[j] = lever arms of the joints after j (for the along-segment correction)
        self._after = np.triu(np.ones((m.njnt, m.njnt)), k=1) * self.lever_arms_m[None, :]

    # ---- model structure -------------------------------------------------------------------
    def _candidate_pairs(self) -> np.ndarray:
        """Geom pairs MuJoCo's filters let collide: (n, 2) geom ids."""
        m = self.model
        excluded = set()
        for i in range(m.nexclude):
            signature = int(m.exclude_signature[i])
            excluded.add((signature >> 16, signature & 0xFFFF))
        weld = m.body_weldid
        pairs = []
        for g1 in range(m.ngeom):
            for g2 in range(g1 + 1, m.ngeom):
                b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
                w1, w2 = int(weld[b1]), int(weld[b2])
                if w1 == w2:
                    continue
                if not (
                    m.geom_contype[g1] & m.geom_conaffinity[g2]
                    or m.geom_contype[g2] & m.geom_conaffinity[g1]
                ):
                    continue
                if (min(b1, b2), max(b1, b2)) in excluded or (min(w1, w2), max(w1, w2)) in excluded:
                    continue
                # MuJoCo's parent filter: a body and its parent (world excluded) never collide.
                p1, p2 = int(weld[m.body_parentid[w1]]), int(weld[m.body_parentid[w2]])
                if w1 and w2 and (p1 == w2 or p2 == w1):
                    continue
                pairs.append((g1, g2))
        return np.array(pairs, dtype=int).reshape(-1, 2)

    def _lever_arms(self) -> np.ndarray:
        """Upper bound per joint on robot-point speed per unit joint speed [m/m, m/rad]."""
        m = self.model
        arms = np.zeros(m.njnt)
        # reach[b]: upper bound on the distance from body b's origin to any geom point in its
        # subtree, computed leaves first (MuJoCo orders children after their parents).
        reach = np.zeros(m.nbody)
        for b in range(m.nbody - 1, 0, -1):
            geoms = np.flatnonzero(m.geom_bodyid == b)
            own = max(
                (float(np.linalg.norm(m.geom_pos[g])) + float(m.geom_rbound[g]) for g in geoms),
                default=0.0,
            )
            reach[b] = max(reach[b], own)
            parent = int(m.body_parentid[b])
            if parent == 0:
                continue
            if m.body_jntnum[b]:
                # body b's origin to the parent's origin goes through the joint anchor.
                j = int(m.body_jntadr[b])
                anchor_b = m.jnt_pos[j]
                anchor_p = m.body_pos[b] + _rotate(m.body_quat[b], anchor_b)
                hop = float(np.linalg.norm(anchor_p)) + float(np.linalg.norm(anchor_b))
            else:
                hop = float(np.linalg.norm(m.body_pos[b]))
            reach[parent] = max(reach[parent], hop + reach[b])
        for j in range(m.njnt):
            b = int(m.jnt_bodyid[j])
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                arms[j] = 1.0
            else:
                arms[j] = float(np.linalg.norm(m.jnt_pos[j])) + reach[b]
        return arms

    @property
    def pair_count(self) -> int:
        """Number of geom pairs checked."""
        return len(self._pairs)

    def geom_name(self, geom_id: int) -> str:
        return self.model.geom(geom_id).name

    # ---- single configurations -------------------------------------------------------------
    def _set(self, q: np.ndarray) -> None:
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)

    def _colliding(self) -> bool:
        mujoco.mj_collision(self.model, self.data)
        return self.data.ncon > 0

    def in_collision(self, q: np.ndarray) -> bool:
        """Whether configuration `q` (7,) has any checked pair closer than `margin_m`."""
        self._set(_check_q(q))
        return self._colliding()

    def is_free(self, q: np.ndarray) -> bool:
        """Not in collision (joint limits are not checked here; see `rapid.motion.validity`)."""
        return not self.in_collision(q)

    def tcp_position(self, q: np.ndarray) -> np.ndarray:
        """`p_world_tcp` (3,) [m] from the model's kinematics."""
        self._set(_check_q(q))
        return self.data.xpos[self._tcp_body].copy()

    def free_and_tcp(self, q: np.ndarray) -> tuple[bool, np.ndarray]:
        """One kinematics pass: (collision-free, `p_world_tcp`)."""
        self._set(q)
        p = self.data.xpos[self._tcp_body].copy()
        return not self._colliding(), p

    def contacts(self, q: np.ndarray) -> list[Contact]:
        """Pairs closer than `margin_m` at `q`, with signed distances [m]."""
        self._set(_check_q(q))
        mujoco.mj_collision(self.model, self.data)
        if self.data.ncon == 0:
            return []  # reading `data.contact` costs more than the collision pass itself
        out = []
        for c in self.data.contact[: self.data.ncon]:
            out.append(Contact(self.geom_name(c.geom1), self.geom_name(c.geom2), float(c.dist)))
        return out

    def clearance(self, q: np.ndarray, max_distance_m: float = 1.0) -> float:
        """Smallest signed distance over the checked pairs at `q` [m], capped at `max_distance_m`
        (negative: penetration depth)."""
        self._set(_check_q(q))
        m, d = self.model, self.data
        best = float(max_distance_m)
        for g1, g2 in self._pairs:
            dist = mujoco.mj_geomDistance(m, d, int(g1), int(g2), best, None)
            best = min(best, dist)
        return best

    def closest_pair(self, q: np.ndarray, max_distance_m: float = 1.0) -> Contact:
        """The closest checked pair at `q` and its signed distance [m]."""
        self._set(_check_q(q))
        m, d = self.model, self.data
        best = Contact("", "", float(max_distance_m))
        for g1, g2 in self._pairs:
            dist = mujoco.mj_geomDistance(m, d, int(g1), int(g2), best.distance_m, None)
            if dist < best.distance_m:
                best = Contact(self.geom_name(g1), self.geom_name(g2), float(dist))
        return best

    # ---- batches and segments --------------------------------------------------------------
    def free_batch(self, Q: np.ndarray) -> np.ndarray:
        """Collision-free flags `(N,)` for configurations `(N, 7)`."""
        Q = _check_q(Q).reshape(-1, 7)
        out = np.empty(len(Q), dtype=bool)
        for i, q in enumerate(Q):
            self._set(q)
            out[i] = not self._colliding()
        return out

    def local_lever_arms(self, q: np.ndarray | None = None) -> np.ndarray:
        """Per joint, the largest distance of a robot geom beyond it from its axis at `q` (or at
        the configuration last loaded) plus the geom's bounding radius [m]; 1 for the gantry."""
        if q is not None:
            self._set(_check_q(q))
        d = self.data
        return self.lever_arms_from(d.geom_xpos[self._robot_geoms], d.xanchor, d.xaxis)

    def frame_snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of the loaded configuration's robot geom positions, joint anchors and axes
        (the inputs of `lever_arms_from`)."""
        d = self.data
        return d.geom_xpos[self._robot_geoms], d.xanchor.copy(), d.xaxis.copy()

    def lever_arms_from(self, P: np.ndarray, A: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """`local_lever_arms` from robot geom positions `P (..., G, 3)`, joint anchors and axes
        `A, Z (..., J, 3)` (batched over leading dimensions)."""
        V = P[..., None, :, :] - A[..., :, None, :]  # (..., J, G, 3)
        along = (V * Z[..., :, None, :]).sum(axis=-1)
        perp = np.sqrt(np.maximum((V * V).sum(axis=-1) - along * along, 0.0))
        r = np.where(self._beyond, perp + self._rbound, 0.0).max(axis=-1)
        return np.where(self._hinge, r, 1.0)

    def sweep_bound(self, dq: np.ndarray, local: np.ndarray | None = None) -> np.ndarray | float:
        """Upper bound on any robot point's displacement along segment(s) `dq` `(..., 7)` [m],
        with the local lever arms at the segment start(s) `(..., 7)` (None: the global ones)."""
        a = np.abs(np.asarray(dq, dtype=float))
        if local is None:
            return a @ self.lever_arms_m
        r = np.minimum(local + a @ self._after.T, self.lever_arms_m)
        r = np.where(self._hinge, r, 1.0)
        return np.sum(r * a, axis=-1)

    def pose_snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the loaded configuration's robot geom positions `(G, 3)` and rotation
        matrices `(G, 9)` (the inputs of `measured_steps`)."""
        d = self.data
        return d.geom_xpos[self._robot_geoms], d.geom_xmat[self._robot_geoms]

    def measured_steps(
        self, X: np.ndarray, R: np.ndarray, dq: np.ndarray, resolution_m: float
    ) -> np.ndarray:
        """Sub-intervals per segment of a path so that no robot point moves more than
        `resolution_m` between samples, from the geom poses at its vertices.

        Args:
            X, R: robot geom positions `(N, G, 3)` and rotations `(N, G, 9)` at the N vertices.
            dq: the N - 1 joint steps `(N - 1, 7)`.

        For a segment, a point p of geom g moves between the vertices by at most
        `M = |dx_g| + rbound_g |dR_g|_F` (its chord), and along the segment stays within
        `e = |p''|max / 8` of that chord, with `|p''| <= 2 (sum_j |dq_j|)(sum_k lever_k |dq_k|)`
        over the arm joints (the gantry only translates). Cut into n equal parts, every part's
        points then stay within `M / (2 n) + 2 e` of a sample, so `n = ceil(M / (res - 4 e))`
        keeps them within `res / 2`. Where the curvature term is too large (`4 e > res / 2`) the
        lever-arm bound is used instead.
        """
        dx = np.linalg.norm(np.diff(X, axis=0), axis=-1)  # (N-1, G)
        dR = np.linalg.norm(np.diff(R, axis=0), axis=-1)
        chord = np.max(dx + self._rbound * dR, axis=-1)  # (N-1,)
        a = np.abs(dq[:, 1:])
        curv = 2.0 * a.sum(axis=1) * (a @ self.lever_arms_m[1:])
        e = curv / 8.0
        room = resolution_m - 4.0 * e
        ok = room > 0.5 * resolution_m
        measured = np.ceil(chord / np.where(ok, room, 1.0))
        lever = np.ceil(self.sweep_bound(dq) / resolution_m)
        return np.where(ok, np.minimum(measured, lever), lever).astype(int)

    def sweep_bound_moved(self, dq: np.ndarray, local: np.ndarray, moved: np.ndarray) -> np.ndarray:
        """As `sweep_bound`, for segments `dq (N, 7)` that start `moved (N, 7)` (absolute joint
        motion, this segment included) after the configuration where `local (N, 7)` was taken."""
        a = np.abs(np.asarray(dq, dtype=float))
        r = np.minimum(local + moved @ self._after.T, self.lever_arms_m)
        r = np.where(self._hinge, r, 1.0)
        return np.sum(r * a, axis=-1)

    def segment_steps(
        self, q_a: np.ndarray, q_b: np.ndarray, local: np.ndarray | None = None
    ) -> int:
        """Number of sub-intervals that keep robot-point displacement <= `resolution_m`
        (`local`: the local lever arms at `q_a`, see `local_lever_arms`)."""
        sweep = float(self.sweep_bound(np.asarray(q_b) - np.asarray(q_a), local))
        return max(1, math.ceil(sweep / self.resolution_m))

    def segment_samples(
        self,
        q_a: np.ndarray,
        q_b: np.ndarray,
        *,
        bisection: bool = True,
        local: np.ndarray | None = None,
    ) -> np.ndarray:
        """Interior samples `(n - 1, 7)` of the segment q_a -> q_b at the model's resolution,
        in bisection order (coarse first, so a blocked segment is found early) or, with
        `bisection=False`, in path order."""
        q_a, q_b = np.asarray(q_a, dtype=float), np.asarray(q_b, dtype=float)
        n = self.segment_steps(q_a, q_b, local)
        if n <= 1:
            return np.empty((0, 7))
        k = np.array(bisection_order(n), dtype=float) if bisection else np.arange(1, n, dtype=float)
        return q_a + (k / n)[:, None] * (q_b - q_a)

    def segment_free(self, q_a: np.ndarray, q_b: np.ndarray) -> bool:
        """Whether every interior sample of q_a -> q_b is free (endpoints are not checked)."""
        for q in self.segment_samples(q_a, q_b):
            self._set(q)
            if self._colliding():
                return False
        return True

    def path_free(self, path: np.ndarray) -> bool:
        """Whether a joint-space polyline `(N, 7)` is free at every vertex and along every segment."""
        return self.first_collision(path) is None

    def first_collision(self, path: np.ndarray) -> tuple[int, np.ndarray] | None:
        """`(segment index, q)` of the first colliding sample along a polyline, or None."""
        path = _check_q(path).reshape(-1, 7)
        for i, q in enumerate(path):
            if i:
                for qs in self.segment_samples(path[i - 1], q, bisection=False):
                    self._set(qs)
                    if self._colliding():
                        return i - 1, qs
            self._set(q)
            if self._colliding():
                return max(i - 1, 0), q.copy()
        return None


_BISECTION: dict[int, list[int]] = {}


def bisection_order(n: int) -> list[int]:
    """The integers 1..n-1 in bisection (van der Corput-like) order, middle first; cached."""
    out = _BISECTION.get(n)
    if out is None:
        out = []
        seen = {0, n}
        level = [(0, n)]
        while level:
            nxt = []
            for lo, hi in level:
                if hi - lo < 2:
                    continue
                mid = (lo + hi) // 2
                if mid not in seen:
                    seen.add(mid)
                    out.append(mid)
                nxt += [(lo, mid), (mid, hi)]
            level = nxt
        if len(_BISECTION) < 4096:  # bounded: segment lengths vary without limit
            _BISECTION[n] = out
    return out


def _rotate(quat_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=float), np.asarray(quat_wxyz, dtype=float))
    return out


def _check_q(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (7,):
        raise KinematicsError(
            f"joint vector needs shape (..., 7) = [gantry_m, j1..j6], got {q.shape}"
        )
    if not np.all(np.isfinite(q)):
        raise KinematicsError("joint vector contains NaN or inf")
    return q
