"""Compiled (numba) kernels of the IK: `GantryIK.solve` / `solve_batch` and the scalar
`URAnalyticIK.solve`, each as one native call.

The numpy path of `GantryIK` is about a hundred small array operations per pose; at 21 candidates x
8 families each costs more in call overhead than in arithmetic, so one pose took longer than an
iterative C++ solver's single seed. These kernels do the same computation as scalar loops in one
call: the gantry candidates (clamped and de-duplicated exactly as `GantryIK.gantry_candidates`),
`URAnalyticIK.solve_components`' closed form for the 8 families (the same `atan2` of the same
arguments, same family indices, same singular-family dropping), the nearest `2 pi`
representatives, the filters, the cost, a stable sort by cost and `ur_gantry_manipulability`. Two
things differ in how, not in what: sines and cosines of the angles come from the `atan2` arguments
(`cos atan2(y, x) = x / |(x, y)|`) instead of `sin`/`cos` calls, and the angles of a family are
only computed once its geometry passed the filters (which need sines and cosines only). So the two
backends agree to rounding (~1e-13 on the largest fields) and return the same solution sets in the
same order; `tests/unit/kinematics/test_kin_compiled.py` checks that. `ur_solve_one` is the scalar
`URAnalyticIK._solve_flat`, formula for formula (identical results).

Constants come from the `GantryIK` instance (`pack_params`: one float64 vector read by index), never
from here. The kernels compile lazily on their first call (a few seconds; `cache=True`: later
processes load the machine code from `__pycache__` in milliseconds), and only `GantryIK` /
`URAnalyticIK` import this module, so importing `rapid.kinematics` does not import numba. Float
semantics are numpy's (`error_model="numpy"`: IEEE results, no Python zero-division checks).

Status codes returned by `solve_one`: 0 ok, 1 the pose is not a finite rigid transform, 2
`q_current` is not finite; the caller raises the error (with the numpy path's message).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["pack_params", "solve_one", "solve_many", "ur_solve_one", "atan2", "N_PARAMS"]

_TAU = 2.0 * math.pi
_INV_TAU = 1.0 / _TAU
_PI = math.pi

# layout of the parameter vector (indices)
_D1, _A2, _A3, _D4, _D5, _D6, _C3OFF, _KC3, _TOL = range(9)
_QLO = 9  # 7 lower limits
_QHI = 16  # 7 upper limits
_W = 23  # 7 joint weights
_WJ, _WP, _WA = 30, 31, 32  # cost weights: joint, proximity, area
_PLATE = 33  # plate centre, base frame (3)
_UP = 36  # plate normal, base frame (3)
_MINCLR, _MINAREA, _VERTICAL, _BELOW = 39, 40, 41, 42
_AXIS = 43  # gantry direction, base frame (3)
_RBW = 46  # R_base_world, row-major (9)
_PWB0 = 55  # p_world_base at q0 = 0 (3)
_RTT = 58  # R_tcp_tool0, row-major (9)
_PTT = 67  # p_tcp_tool0 (3)
_TRAVEL_LO, _TRAVEL_HI, _OFF_LO, _OFF_HI = 70, 71, 72, 73
_ORTHO = 74  # rigidity tolerance of the pose check
N_PARAMS = 75

# columns of the per-solution value block
_V_COST, _V_DJ, _V_PROX, _V_APEN, _V_CLR, _V_AREA, _V_MANIP = range(7)
_N_VALS = 7


def pack_params(
    *,
    dh: tuple[float, ...],
    c3_off: float,
    k_c3: float,
    singular_tol: float,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    joint_weights: np.ndarray,
    cost_weights: tuple[float, float, float],
    plate_b: tuple[float, ...],
    up_b: tuple[float, ...],
    min_clearance_m: float,
    min_triangle_area_m2: float,
    vertical: bool,
    below_plate: bool,
    axis_base: np.ndarray,
    R_bw: np.ndarray,
    p_wb0: np.ndarray,
    R_tcp_tool0: np.ndarray,
    p_tcp_tool0: np.ndarray,
    travel: tuple[float, float],
    off_range: tuple[float, float],
    ortho_tol: float,
) -> np.ndarray:
    """The kernels' parameter vector `(N_PARAMS,)` from the solver's constants (`dh` = d1, a2,
    a3, d4, d5, d6 [m]; frames and units as in `GantryIK`)."""
    P = np.empty(N_PARAMS)
    P[0:6] = dh
    P[_C3OFF], P[_KC3], P[_TOL] = c3_off, k_c3, singular_tol
    P[_QLO : _QLO + 7] = q_lower
    P[_QHI : _QHI + 7] = q_upper
    P[_W : _W + 7] = joint_weights
    P[_WJ], P[_WP], P[_WA] = cost_weights
    P[_PLATE : _PLATE + 3] = plate_b
    P[_UP : _UP + 3] = up_b
    P[_MINCLR], P[_MINAREA] = min_clearance_m, min_triangle_area_m2
    P[_VERTICAL], P[_BELOW] = float(vertical), float(below_plate)
    P[_AXIS : _AXIS + 3] = axis_base
    P[_RBW : _RBW + 9] = np.asarray(R_bw, dtype=float).reshape(9)
    P[_PWB0 : _PWB0 + 3] = p_wb0
    P[_RTT : _RTT + 9] = np.asarray(R_tcp_tool0, dtype=float).reshape(9)
    P[_PTT : _PTT + 3] = p_tcp_tool0
    P[_TRAVEL_LO], P[_TRAVEL_HI] = travel
    P[_OFF_LO], P[_OFF_HI] = off_range
    P[_ORTHO] = ortho_tol
    return P


# atan2 for the enumeration: fdlibm's atan polynomial (|u| <= 7/16, < 1 ulp) after a reduction
# by octant done with selects instead of branches. glibc's atan2 is correctly rounded but ~20 ns
# with unpredictable branches, and the enumeration calls it ~440 times per pose; this one takes
# ~13 ns and is within 1.3 ulp of it (tests/unit/kinematics/test_kin_compiled.py), as close as
# numpy's own vectorised arctan2 is. The coefficients are those of fdlibm's s_atan.c:
#   Copyright (C) 1993 by Sun Microsystems, Inc. All rights reserved.
#   Developed at SunSoft, a Sun Microsystems, Inc. business.
#   Permission to use, copy, modify, and distribute this software is freely granted,
#   provided that this notice is preserved.
_AT0, _AT1, _AT2, _AT3 = (
    3.33333333333329318027e-01,
    -1.99999999998764832476e-01,
    1.42857142725034663711e-01,
    -1.11111104054623557880e-01,
)
_AT4, _AT5, _AT6, _AT7 = (
    9.09088713343650656196e-02,
    -7.69187620504482999495e-02,
    6.66107313738753120669e-02,
    -5.83357013379057348645e-02,
)
_AT8, _AT9, _AT10 = (
    4.97687799461593236017e-02,
    -3.65315727442169155270e-02,
    1.62858201153657823623e-02,
)
_PIO4_HI, _PIO4_LO = 7.85398163397448278999e-01, 3.06161699786838301793e-17
_PIO2_HI, _PIO2_LO = 1.57079632679489655800e00, 6.12323399573676603587e-17
_PI_HI, _PI_LO = 3.14159265358979311600e00, 1.22464679914735317720e-16
_TAN_PI_8 = 0.41421356237309503


@numba.njit(cache=True, nogil=True, error_model="numpy")
def atan2(y, x):
    """`math.atan2(y, x)` within 1.3 ulp for finite arguments (signed zeros as the standard)."""
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    num = ax if swap else ay
    den = ay if swap else ax
    t = num / den if den > 0.0 else 0.0  # in [0, 1]
    big = t > _TAN_PI_8
    u = (t - 1.0) / (t + 1.0) if big else t  # atan t = pi/4 + atan u, |u| <= tan(pi/8)
    z = u * u
    w = z * z
    s1 = z * (_AT0 + w * (_AT2 + w * (_AT4 + w * (_AT6 + w * (_AT8 + w * _AT10)))))
    s2 = w * (_AT1 + w * (_AT3 + w * (_AT5 + w * (_AT7 + w * _AT9))))
    p = u * (s1 + s2)
    r = (_PIO4_HI - ((p - _PIO4_LO) - u)) if big else (u - p)
    r = ((_PIO2_HI - r) + _PIO2_LO) if swap else r
    left = x < 0.0 or (x == 0.0 and math.copysign(1.0, x) < 0.0)
    r = ((_PI_HI - r) + _PI_LO) if left else r
    return math.copysign(r, y)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _wrap(x: float) -> float:
    """Angle in [-pi, pi], the same expression as `ur_ik._wrap_np`."""
    return x - _TAU * np.rint(x * _INV_TAU)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _manipulability(c1, s1, c2, s2, s3, c23, s23, c234, s234, c5, s5, P):
    """`jacobian.ur_gantry_manipulability` for one configuration, from the sines and cosines of
    t1, t2, t3, t2 + t3, t2 + t3 + t4 and t5 (same expression order after them)."""
    d4, a2, a3, d5 = P[_D4], P[_A2], P[_A3], P[_D5]
    ax, ay, az = P[_AXIS], P[_AXIS + 1], P[_AXIS + 2]
    a1x = c1 * ax + s1 * ay
    a1y = az
    a1z = s1 * ax - c1 * ay
    x4, y4 = d5 * s234, -d5 * c234
    x3, y3 = a3 * c23 + x4, a3 * s23 + y4
    x2, y2 = a2 * c2 + x3, a2 * s2 + y3
    detm = a2 * a3 * s3
    delta = x2 * s5 * detm
    n1 = -a1z * s5 * detm
    n5 = c234 * n1
    n6 = -a1z * s234 * detm
    b0 = s5 * (x2 * a1x + d4 * a1z)
    b1 = x2 * s5 * a1y
    b2 = c5 * s234 * a1z
    n2 = b0 * (x3 - x4) + y3 * (b1 - b2 * x4) - y4 * (b1 - b2 * x3)
    n3 = -y2 * (b1 - b2 * x4) - b0 * (x2 - x4) - y4 * (x2 * b2 - b1)
    n4 = -y2 * (x3 * b2 - b1) + y3 * (x2 * b2 - b1) + b0 * (x2 - x3)
    return math.sqrt(delta * delta + n1 * n1 + n2 * n2 + n3 * n3 + n4 * n4 + n5 * n5 + n6 * n6)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _candidate(R, p0, p1, p2, g, qc, P, k0, q_out, v_out, idx_out, n):
    """All 8 families of one gantry candidate `g` [m] (flange at `p` in the base frame): the valid
    ones are appended at row `n` of the outputs with flat index `k0 + family`; returns the new n.

    The angles follow `URAnalyticIK.solve_components` (the same `atan2` of the same arguments, by
    the `atan2` above) and the filters and cost `GantryIK._enumerate`. Sines and cosines of the
    angles are not recomputed with `sin`/`cos` as the numpy path does, but taken from the `atan2`
    arguments they came from (`cos atan2(y, x) = x / |(x, y)|`; sums by the addition formulas):
    equal to rounding, and the kernel spends its time on ~20 `atan2` per candidate instead of ~60
    transcendental calls.
    """
    d1, a2, a3, d4, d5, d6 = P[_D1], P[_A2], P[_A3], P[_D4], P[_D5], P[_D6]
    tol = P[_TOL]
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    # 1. shoulder: wrist centre w = p - d6 z6
    wx = p0 - d6 * r02
    wy = p1 - d6 * r12
    wz = p2 - d6 * r22
    disc = wx * wx + wy * wy - d4 * d4
    if not disc >= tol * tol:
        return n
    sq = math.sqrt(disc)
    # geometry of the filters (base frame): wrist centre relative to the plate, same per family
    px_, py_, pz_ = P[_PLATE], P[_PLATE + 1], P[_PLATE + 2]
    ux_, uy_, uz_ = P[_UP], P[_UP + 1], P[_UP + 2]
    vx = wx - px_
    vy = wy - py_
    vz = wz - pz_
    if P[_VERTICAL] != 0.0:
        d_ee = -(vx * ux_ + vy * uy_ + vz * uz_)
    else:
        d_ee = math.sqrt(vx * vx + vy * vy + vz * vz)
    if not d_ee >= P[_MINCLR]:
        return n
    below = P[_BELOW] != 0.0
    if below and not (vx * ux_ + vy * uy_ + vz * uz_ < 0.0):
        return n
    min_area = P[_MINAREA]
    wj, wp, wa = P[_WJ], P[_WP], P[_WA]
    prox = wp / d_ee
    dq0 = g - qc[0]
    dj0 = P[_W] * dq0 * dq0
    at_wxy = atan2(wy, wx)  # the wrist centre's azimuth, shared by both shoulder roots
    inv_rr = 1.0 / (wx * wx + wy * wy)
    y0 = wz - d1
    c3_off, k_c3 = P[_C3OFF], P[_KC3]
    for ks in range(2):
        r1x = sq if ks == 0 else sq * -1.0
        # cos, sin of t1 = atan2(wy, wx) + atan2(d4, r1x), |(r1x, d4)| = |(wx, wy)|
        c1 = (wx * r1x - wy * d4) * inv_rr
        s1 = (wy * r1x + wx * d4) * inv_rr
        # 2. wrist: u = R^T z1 = (s5 c6, -s5 s6, c5)
        ux = r00 * s1 - r10 * c1
        uy = r01 * s1 - r11 * c1
        c5 = r02 * s1 - r12 * c1
        s5 = math.hypot(ux, uy)
        if not s5 >= tol:
            continue
        c6, s6 = ux / s5, -uy / s5
        inv_n5 = 1.0 / math.sqrt(s5 * s5 + c5 * c5)
        ct5, st5 = c5 * inv_n5, s5 * inv_n5
        e0 = c1 * r00 + s1 * r10
        e1 = c1 * r01 + s1 * r11
        e2 = c1 * r02 + s1 * r12
        xd = s6 * e0 + c6 * e1
        az = s6 * r20 + c6 * r21
        sy = c5 * (c6 * r20 - s6 * r21) - s5 * r22
        sx = c5 * (c6 * e0 - s6 * e1) - s5 * e2
        inv_h = 1.0 / math.sqrt(sx * sx + sy * sy)
        # the angles of this shoulder root: computed only once one of its families passes the
        # geometric filters (which need sines and cosines only)
        t1w = t5 = t6 = t234 = 0.0
        shoulder_angles = False
        for kw in range(2):
            if kw == 0:
                dd = d5 * 1.0
                c234, s234, sgn5 = sx * inv_h, sy * inv_h, st5
            else:  # the other wrist root: t5 -> -t5, t6 -> t6 + pi, t234 -> t234 + pi
                dd = d5 * -1.0
                c234, s234, sgn5 = -sx * inv_h, -sy * inv_h, -st5
            # 3. planar 3R (joints 2-4) in frame 1
            X = r1x + xd * dd
            Y = y0 + az * dd
            c3 = (X * X + Y * Y - c3_off) * k_c3
            s3sq = 1.0 - c3 * c3
            if not s3sq >= tol * tol:
                continue
            s3 = math.sqrt(s3sq)
            bx = a2 + a3 * c3
            by = a3 * s3
            inv_rho = 1.0 / math.sqrt(X * X + Y * Y)
            inv_rb = 1.0 / math.sqrt(bx * bx + by * by)
            cphi, sphi = X * inv_rho, Y * inv_rho
            cb, sb = bx * inv_rb, by * inv_rb
            inv_n3 = 1.0 / math.sqrt(s3 * s3 + c3 * c3)
            ct3, st3 = c3 * inv_n3, s3 * inv_n3
            phi = 0.0
            beta = 0.0
            t3 = 0.0
            angles = False  # phi, beta, t3 computed only once a family passes the geometry
            for ke in range(2):
                if ke == 0:  # t2 = phi - beta, t3 = +t3
                    c2 = cphi * cb + sphi * sb
                    s2 = sphi * cb - cphi * sb
                    s3e = st3
                else:  # t2 = phi + beta, t3 = -t3
                    c2 = cphi * cb - sphi * sb
                    s2 = sphi * cb + cphi * sb
                    s3e = -st3
                # plate-elbow-wrist triangle
                c2a = a2 * c2
                ex = c2a * c1 - px_
                ey = c2a * s1 - py_
                ez = (d1 - pz_) + a2 * s2
                cx = ey * vz - ez * vy
                cy = ez * vx - ex * vz
                cz = ex * vy - ey * vx
                area = 0.5 * math.sqrt(cx * cx + cy * cy + cz * cz)
                if not area >= min_area:
                    continue
                if below and not (ex * ux_ + ey * uy_ + ez * uz_ < 0.0):
                    continue
                if not shoulder_angles:
                    t1w = _wrap(at_wxy + atan2(d4, r1x))
                    t5 = atan2(s5, c5)
                    t6 = atan2(-uy, ux)
                    t234 = atan2(sy, sx)
                    shoulder_angles = True
                if not angles:
                    phi = atan2(Y, X)
                    beta = atan2(by, bx)
                    t3 = atan2(s3, c3)
                    angles = True
                if ke == 0:
                    t2 = phi - beta * 1.0
                    t3e = t3 * 1.0
                else:
                    t2 = phi - beta * -1.0
                    t3e = t3 * -1.0
                if kw == 0:
                    t234w = t234 + 0.0
                    t5w = t5 * 1.0
                    t6w = _wrap(t6 + 0.0)
                else:
                    t234w = t234 + _PI
                    t5w = t5 * -1.0
                    t6w = _wrap(t6 + _PI)
                t2w = _wrap(t2)
                t4w = _wrap(t234w - t2 - t3e)
                # nearest 2 pi representatives within the limits
                r1 = _rep(t1w, qc[1], P[_QLO + 1], P[_QHI + 1])
                r2 = _rep(t2w, qc[2], P[_QLO + 2], P[_QHI + 2])
                r3 = _rep(t3e, qc[3], P[_QLO + 3], P[_QHI + 3])
                r4 = _rep(t4w, qc[4], P[_QLO + 4], P[_QHI + 4])
                r5 = _rep(t5w, qc[5], P[_QLO + 5], P[_QHI + 5])
                r6 = _rep(t6w, qc[6], P[_QLO + 6], P[_QHI + 6])
                if not (
                    _within(r1, P[_QLO + 1], P[_QHI + 1])
                    and _within(r2, P[_QLO + 2], P[_QHI + 2])
                    and _within(r3, P[_QLO + 3], P[_QHI + 3])
                    and _within(r4, P[_QLO + 4], P[_QHI + 4])
                    and _within(r5, P[_QLO + 5], P[_QHI + 5])
                    and _within(r6, P[_QLO + 6], P[_QHI + 6])
                ):
                    continue
                # cost
                a = r1 - qc[1]
                b = r2 - qc[2]
                c = r3 - qc[3]
                d = r4 - qc[4]
                e = r5 - qc[5]
                f = r6 - qc[6]
                s = (
                    a * a * P[_W + 1]
                    + b * b * P[_W + 2]
                    + c * c * P[_W + 3]
                    + d * d * P[_W + 4]
                    + e * e * P[_W + 5]
                    + f * f * P[_W + 6]
                )
                dj = math.sqrt(dj0 + s)
                q_out[n, 0] = g
                q_out[n, 1] = r1
                q_out[n, 2] = r2
                q_out[n, 3] = r3
                q_out[n, 4] = r4
                q_out[n, 5] = r5
                q_out[n, 6] = r6
                v_out[n, _V_COST] = wj * dj + prox + wa / area
                v_out[n, _V_DJ] = dj
                v_out[n, _V_PROX] = 1.0 / d_ee
                v_out[n, _V_APEN] = 1.0 / area
                v_out[n, _V_CLR] = d_ee
                v_out[n, _V_AREA] = area
                c23 = c2 * ct3 - s2 * s3e
                s23 = s2 * ct3 + c2 * s3e
                v_out[n, _V_MANIP] = _manipulability(
                    c1, s1, c2, s2, s3e, c23, s23, c234, s234, ct5, sgn5, P
                )
                idx_out[n] = k0 + 4 * ks + 2 * kw + ke
                n += 1
    return n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _rep(t, ref, lo, hi):
    """The representative `t + 2 pi k` nearest `ref`, moved into [lo, hi] where one step can."""
    r = t + _TAU * np.rint((ref - t) * _INV_TAU)
    if r > hi:
        r = r - _TAU
    if r < lo:
        r = r + _TAU
    return r


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _within(r, lo, hi):
    return r >= lo and r <= hi


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pose_ok(T, tol):
    """`gantry._check_pose` for one pose (same arithmetic): finite and rigid within `tol`."""
    a, b, c, x = T[0, 0], T[0, 1], T[0, 2], T[0, 3]
    d, e, f, y = T[1, 0], T[1, 1], T[1, 2], T[1, 3]
    g, h, i, z = T[2, 0], T[2, 1], T[2, 2], T[2, 3]
    l0, l1, l2, l3 = T[3, 0], T[3, 1], T[3, 2], T[3, 3]
    s_last = 0.0 + l0 + l1 + l2 + l3
    if not math.isfinite(a + b + c + d + e + f + g + h + i + x + y + z + s_last):
        return False
    err = max(
        abs(a * a + d * d + g * g - 1.0),
        abs(b * b + e * e + h * h - 1.0),
        abs(c * c + f * f + i * i - 1.0),
        abs(a * b + d * e + g * h),
        abs(a * c + d * f + g * i),
        abs(b * c + e * f + h * i),
        abs(a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) - 1.0),
        abs(l0) + abs(l1) + abs(l2) + abs(l3 - 1.0),
    )
    return not err > tol


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _base_tool0(T, P, R_b, p_b):
    """`R_base_tool0` into `R_b` and the flange position at q0 = 0 (base frame) into `p_b`."""
    # p_w_tool0 = p_wt + R_wt @ p_tcp_tool0 - p_wb0; p_b = R_bw @ that
    v = np.empty(3)
    for r in range(3):
        v[r] = (
            T[r, 3]
            + (T[r, 0] * P[_PTT] + T[r, 1] * P[_PTT + 1] + T[r, 2] * P[_PTT + 2])
            - P[_PWB0 + r]
        )
    M = np.empty((3, 3))  # R_bw @ R_wt
    for r in range(3):
        for c in range(3):
            M[r, c] = (
                P[_RBW + 3 * r] * T[0, c]
                + P[_RBW + 3 * r + 1] * T[1, c]
                + P[_RBW + 3 * r + 2] * T[2, c]
            )
    for r in range(3):
        p_b[r] = P[_RBW + 3 * r] * v[0] + P[_RBW + 3 * r + 1] * v[1] + P[_RBW + 3 * r + 2] * v[2]
        for c in range(3):
            R_b[r, c] = (
                M[r, 0] * P[_RTT + c] + M[r, 1] * P[_RTT + 3 + c] + M[r, 2] * P[_RTT + 6 + c]
            )


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _enumerate(R_b, p_b, g, skip, qc, P, q_buf, v_buf, idx_buf):
    """All valid (candidate, family) pairs of one pose into the buffers; returns their number."""
    ax, ay, az = P[_AXIS], P[_AXIS + 1], P[_AXIS + 2]
    n = 0
    for j in range(g.shape[0]):
        if skip[j]:
            continue
        gj = g[j]
        n = _candidate(
            R_b,
            p_b[0] - gj * ax,
            p_b[1] - gj * ay,
            p_b[2] - gj * az,
            gj,
            qc,
            P,
            8 * j,
            q_buf,
            v_buf,
            idx_buf,
            n,
        )
    return n


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _stable_order(v_buf, n, order):
    """`np.argsort(v_buf[:n, cost], kind="stable")` into `order[:n]`, by counting ranks.

    rank(i) = #{j: c_j < c_i} + #{j < i: c_j == c_i} is the stable sort's position of i; for the
    ~100 costs of a pose this branch-free count is faster than a merge sort, whose comparisons are
    unpredictable. It needs costs without NaN, which holds: every term is finite or +inf (weights
    finite and >= 0, d_ee and A bounded below by positive filter floors, angles finite), and +inf
    ties keep the index order as in the stable sort.
    """
    key = np.empty(n)
    for i in range(n):
        key[i] = v_buf[i, _V_COST]
    for i in range(n):
        ki = key[i]
        c = 0
        for j in range(n):
            kj = key[j]
            c += np.int64(kj < ki) + np.int64((kj == ki) & (j < i))
        order[c] = i
    return order[:n]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def solve_one(T, qc, offsets, P):
    """`GantryIK.solve` for one pose `T` `(4, 4)` from `qc` `(7,)`.

    Returns `(status, q (n, 7), values (7, n), family (n,), gantry candidates (G,))`, sorted by
    cost (stable); `values` rows: cost, joint distance, 1/d_ee, 1/A, d_ee, A, manipulability.
    """
    G = offsets.shape[0]
    if not _pose_ok(T, P[_ORTHO]):
        return 1, np.empty((0, 7)), np.empty((_N_VALS, 0)), np.empty(0, np.int64), np.empty(0)
    for k in range(7):
        if not math.isfinite(qc[k]):
            return 2, np.empty((0, 7)), np.empty((_N_VALS, 0)), np.empty(0, np.int64), np.empty(0)
    # gantry candidates, exactly as GantryIK.gantry_candidates
    lo, hi = P[_TRAVEL_LO], P[_TRAVEL_HI]
    q0 = qc[0]
    c = np.empty(G)
    for j in range(G):
        c[j] = q0 + offsets[j]
    if lo <= q0 + P[_OFF_LO] and q0 + P[_OFF_HI] <= hi:
        g = c
    else:
        for j in range(G):
            c[j] = min(max(c[j], lo), hi)
        m = 1
        for j in range(1, G):
            if c[j] != c[j - 1]:
                c[m] = c[j]
                m += 1
        g = c[:m].copy()
    m = g.shape[0]
    R_b = np.empty((3, 3))
    p_b = np.empty(3)
    _base_tool0(T, P, R_b, p_b)
    K = 8 * m
    q_buf = np.empty((K, 7))
    v_buf = np.empty((K, _N_VALS))
    idx_buf = np.empty(K, np.int64)
    skip = np.zeros(m, np.bool_)
    n = _enumerate(R_b, p_b, g, skip, qc, P, q_buf, v_buf, idx_buf)
    order = _stable_order(v_buf, n, np.empty(K, np.int64))
    q = np.empty((n, 7))
    vals = np.empty((_N_VALS, n))
    fam = np.empty(n, np.int64)
    for i in range(n):
        s = order[i]
        for k in range(7):
            q[i, k] = q_buf[s, k]
        for k in range(_N_VALS):
            vals[k, i] = v_buf[s, k]
        fam[i] = idx_buf[s] & 7
    return 0, q, vals, fam, g


@numba.njit(cache=True, nogil=True, error_model="numpy")
def solve_many(R_b, p_b, qc, offsets, P):
    """`GantryIK.solve_batch` for N poses given as `R_base_tool0` `(N, 3, 3)` and flange positions
    at q0 = 0 `(N, 3)`, from `qc` `(N, 7)`: arrays padded to K = 8 G per pose as `IKBatchResult`.

    Returns `(q (N, K, 7), values (7, N, K), family (N, K), n_valid (N,), candidates (N,),
    gantry candidates (N, G) with NaN at duplicates)`.
    """
    N = R_b.shape[0]
    G = offsets.shape[0]
    K = 8 * G
    lo, hi = P[_TRAVEL_LO], P[_TRAVEL_HI]
    q = np.full((N, K, 7), np.nan)
    vals = np.empty((_N_VALS, N, K))
    fam = np.full((N, K), -1, np.int64)
    n_valid = np.zeros(N, np.int64)
    cand = np.zeros(N, np.int64)
    g_out = np.empty((N, G))
    q_buf = np.empty((K, 7))
    v_buf = np.empty((K, _N_VALS))
    idx_buf = np.empty(K, np.int64)
    order_buf = np.empty(K, np.int64)
    g = np.empty(G)
    skip = np.zeros(G, np.bool_)
    pad = (np.inf, np.inf, np.inf, np.inf, np.nan, np.nan, np.nan)
    for i in range(N):
        q0 = qc[i, 0]
        for j in range(G):
            g[j] = min(max(q0 + offsets[j], lo), hi)
            skip[j] = j > 0 and g[j] == g[j - 1]
            g_out[i, j] = np.nan if skip[j] else g[j]
            if not skip[j]:
                cand[i] += 8
        n = _enumerate(R_b[i], p_b[i], g, skip, qc[i], P, q_buf, v_buf, idx_buf)
        n_valid[i] = n
        order = _stable_order(v_buf, n, order_buf)
        for r in range(n):
            s = order[r]
            for k in range(7):
                q[i, r, k] = q_buf[s, k]
            for k in range(_N_VALS):
                vals[k, i, r] = v_buf[s, k]
            fam[i, r] = idx_buf[s] & 7
        for r in range(n, K):
            for k in range(_N_VALS):
                vals[k, i, r] = pad[k]
    return q, vals, fam, n_valid, cand, g_out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def ur_solve_one(T, C):
    """`URAnalyticIK._solve_flat` for one flange pose `T` `(4, 4)` (base frame): the scalar path's
    formulas in the same order. `C` = (d1, a2, a3, d4, d5, d6, c3_off, k_c3, tol).

    Returns `(status, q (n, 6), family (n,))`; status 1 when `T` is not finite.
    """
    r00, r01, r02, px = T[0, 0], T[0, 1], T[0, 2], T[0, 3]
    r10, r11, r12, py = T[1, 0], T[1, 1], T[1, 2], T[1, 3]
    r20, r21, r22, pz = T[2, 0], T[2, 1], T[2, 2], T[2, 3]
    out = np.empty((8, 6))
    fam = np.empty(8, np.int64)
    if not math.isfinite(px + py + pz + r00 + r01 + r02 + r10 + r11 + r12 + r20 + r21 + r22):
        return 1, out[:0], fam[:0]
    d1, a2, a3, d4, d5, d6 = C[0], C[1], C[2], C[3], C[4], C[5]
    c3_off, k_c3, tol = C[6], C[7], C[8]
    n = 0
    wx, wy, wz = px - d6 * r02, py - d6 * r12, pz - d6 * r22
    rr = wx * wx + wy * wy
    disc = rr - d4 * d4
    if disc < tol * tol:
        return 0, out[:0], fam[:0]
    sq = math.sqrt(disc)
    inv = 1.0 / rr
    y0 = wz - d1
    for ks in range(2):
        r1x = -sq if ks else sq
        c1 = (wx * r1x - wy * d4) * inv
        s1 = (wy * r1x + wx * d4) * inv
        t1 = math.atan2(s1, c1)
        ux = r00 * s1 - r10 * c1
        uy = r01 * s1 - r11 * c1
        c5 = r02 * s1 - r12 * c1
        s5 = math.sqrt(ux * ux + uy * uy)
        if s5 < tol:
            continue
        t5 = math.atan2(s5, c5)
        t6 = math.atan2(-uy, ux)
        c6, s6 = ux / s5, -uy / s5
        e0 = c1 * r00 + s1 * r10
        e1 = c1 * r01 + s1 * r11
        e2 = c1 * r02 + s1 * r12
        xd = s6 * e0 + c6 * e1
        az = s6 * r20 + c6 * r21
        t234 = math.atan2(c5 * (c6 * r20 - s6 * r21) - s5 * r22, c5 * (c6 * e0 - s6 * e1) - s5 * e2)
        for kw in range(2):
            if kw:
                t5, dd = -t5, -d5
                t6 = t6 - _PI if t6 >= 0.0 else t6 + _PI
                t234 = t234 - _PI if t234 >= 0.0 else t234 + _PI
            else:
                dd = d5
            X = r1x + dd * xd
            Y = y0 + dd * az
            c3 = (X * X + Y * Y - c3_off) * k_c3
            s3sq = 1.0 - c3 * c3
            if s3sq < tol * tol:
                continue
            s3 = math.sqrt(s3sq)
            phi = math.atan2(Y, X)
            beta = math.atan2(a3 * s3, a2 + a3 * c3)
            t3 = math.atan2(s3, c3)
            t2a = (phi - beta + _PI) % _TAU - _PI
            t2b = (phi + beta + _PI) % _TAU - _PI
            out[n, 0] = t1
            out[n, 1] = t2a
            out[n, 2] = t3
            out[n, 3] = (t234 - t2a - t3 + _PI) % _TAU - _PI
            out[n, 4] = t5
            out[n, 5] = t6
            out[n + 1, 0] = t1
            out[n + 1, 1] = t2b
            out[n + 1, 2] = -t3
            out[n + 1, 3] = (t234 - t2b + t3 + _PI) % _TAU - _PI
            out[n + 1, 4] = t5
            out[n + 1, 5] = t6
            fam[n] = 4 * ks + 2 * kw
            fam[n + 1] = 4 * ks + 2 * kw + 1
            n += 2
    return 0, out[:n], fam[:n]
