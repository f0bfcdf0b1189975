"""Windowed bundle adjustment: camera poses and map points refined jointly (plain numpy).

The visual odometry's local map refinement at each new keyframe, as PTAM's and ORB-SLAM's
local bundle adjustment (Triggs et al., "Bundle Adjustment - A Modern Synthesis", 2000;
Hartley & Zisserman, appendix A6). It minimises the robust (Huber) sum of squared
reprojection errors

    sum_i rho(|pi(R_WC_k^T (X_j - c_k)) - u_i|^2 / sigma^2),    i = (k, j) an observation,

over the *free* keyframes' poses (``R <- R exp(d_theta)``, ``c <- c + d_c``: the perturbation of
:func:`hapticnav.odometry.vo.pose_jacobian`) and the *free* points, the other keyframes (the
initialisation's, and those outside the window that observe the window's points) held fixed:
they hold the gauge, position, orientation and metric scale. Levenberg-Marquardt on the
normal equations, the points eliminated by the Schur complement (their 3 x 3 blocks are
inverted independently); the reduced camera system is small (6 per free keyframe) and dense.

Inertial factors (optional, :class:`InertialChain`; visual-inertial local bundle adjustment as
in OKVIS, VINS-Mono and ORB-SLAM3, Leutenegger et al. IJRR 2015; Qin et al. T-RO 2018): between
consecutive keyframes ``a, b`` of a chain, the IMU's acceleration in W integrated over the
interval, ``dv`` once and ``dp`` twice (from rest: the start velocity is the keyframe's), ties
their body positions ``p = c + R_WC o`` (``o`` the body origin in the camera frame) and the
keyframes' velocities ``v`` (three more unknowns per chained keyframe):

    r_p = p_b - p_a - v_a dt - a0 dt^2 / 2 - dp,       r_v = v_b - v_a - a0 dt - dv,

with ``a0`` one unknown acceleration shared by the chain: what the integration missed (the
filter's bias and tilt errors, which it carries; its prior std ``accel_offset_sigma``). They
make the window's displacements metric where the IMU's accelerations change: a map whose scale
drifts along a leg no longer matches the IMU's displacements between its keyframes. They touch
no point, so they add to the reduced camera system only (the velocities and ``a0`` appended to its
unknowns).

The covariance of the free poses (the inverse of the undamped reduced system at the solution)
is returned with the result: how well the fixed keyframes and the points determine them, the
map's own uncertainty that a frame tracked on these points inherits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hapticnav.common.rotation import rotation_exp, rotation_log


@dataclass(frozen=True)
class InertialChain:
    """The IMU's factors between consecutive keyframes (module docstring).

    Attributes:
        nodes: (N,) the chained keyframes' indices, in time order (N >= 2).
        dp_W: (N-1, 3) the IMU's acceleration in W (gravity removed) integrated twice from
            rest over each interval, m.
        dv_W: (N-1, 3) integrated once, m/s.
        dt_s: (N-1,) the intervals, s (> 0).
        sigma_p_m: (N-1,) the std of each ``r_p``, m; sigma_v_m_per_s: of each ``r_v``, m/s.
        v_W: (N, 3) the keyframes' velocities to start from, m/s.
        body_origin_C: (3,) the body frame's origin in the camera frame, m.
        accel_offset_sigma: the prior std of the shared acceleration offset, m/s^2.
        v_prior_W: (N, 3) a prior on each keyframe's velocity, m/s (None: none) ...
        v_prior_sigma: (N,) ... with these stds, m/s (inf: none for that keyframe).
    """

    nodes: np.ndarray
    dp_W: np.ndarray
    dv_W: np.ndarray
    dt_s: np.ndarray
    sigma_p_m: np.ndarray
    sigma_v_m_per_s: np.ndarray
    v_W: np.ndarray
    body_origin_C: np.ndarray
    accel_offset_sigma: float
    v_prior_W: np.ndarray | None = None
    v_prior_sigma: np.ndarray | None = None

    def __post_init__(self):
        n = len(self.nodes)
        shapes = {
            "dp_W": (n - 1, 3),
            "dv_W": (n - 1, 3),
            "dt_s": (n - 1,),
            "sigma_p_m": (n - 1,),
            "sigma_v_m_per_s": (n - 1,),
            "v_W": (n, 3),
            "body_origin_C": (3,),
        }
        if n < 2:
            raise ValueError(f"an inertial chain needs two keyframes or more; got {n}")
        for name, shape in shapes.items():
            a = np.asarray(getattr(self, name), float)
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise ValueError(f"InertialChain.{name} must be finite of shape {shape}")
        positive = (self.dt_s, self.sigma_p_m, self.sigma_v_m_per_s, [self.accel_offset_sigma])
        if not all(np.all(np.asarray(a, float) > 0) for a in positive):
            raise ValueError("InertialChain's intervals and stds must be > 0")
        if (self.v_prior_W is None) != (self.v_prior_sigma is None):
            raise ValueError("InertialChain.v_prior_W and v_prior_sigma go together")
        if self.v_prior_W is not None:
            a = np.asarray(self.v_prior_W, float)
            sig = np.asarray(self.v_prior_sigma, float)
            if a.shape != (n, 3) or not np.all(np.isfinite(a)) or sig.shape != (n,):
                raise ValueError(
                    "InertialChain.v_prior_W must be finite (N, 3), v_prior_sigma (N,)"
                )
            if not np.all(sig > 0):
                raise ValueError("InertialChain.v_prior_sigma must be > 0 (inf: none)")


@dataclass(frozen=True)
class BundleResult:
    """What :func:`bundle_adjust` found.

    Attributes:
        R_WC: (K, 3, 3) the keyframes' rotations (the fixed ones unchanged).
        c_W: (K, 3) their centres.
        points_W: (N, 3) the points (those not free unchanged).
        cost_initial: the robust cost before, px^2 / sigma^2 summed.
        cost_final: after.
        iterations: LM iterations run.
        pose_covariance: (F, 6, 6) the covariance of each free keyframe's perturbation
            ``[d_theta rad, d_c m]`` (F = free keyframes, in index order), with the
            observations' ``sigma_px``; NaN where the reduced system is singular.
        v_W: (N, 3) the inertial chain's velocities (None without a chain), m/s.
        accel_offset_W: (3,) its acceleration offset ``a0`` (None without), m/s^2.
    """

    R_WC: np.ndarray
    c_W: np.ndarray
    points_W: np.ndarray
    cost_initial: float
    cost_final: float
    iterations: int
    pose_covariance: np.ndarray
    v_W: np.ndarray | None = None
    accel_offset_W: np.ndarray | None = None


def _skew_rows(p: np.ndarray) -> np.ndarray:
    """(N, 3, 3) skew matrices ``[p]x`` of rows ``p`` (N, 3)."""
    s = np.zeros((len(p), 3, 3))
    s[:, 0, 1], s[:, 0, 2] = -p[:, 2], p[:, 1]
    s[:, 1, 0], s[:, 1, 2] = p[:, 2], -p[:, 0]
    s[:, 2, 0], s[:, 2, 1] = -p[:, 1], p[:, 0]
    return s


def _residuals(R_WC, c_W, points_W, obs_kf, obs_pt, obs_uv, K):
    """Camera-frame points (M, 3) and reprojection residuals (M, 2), px."""
    p_C = np.einsum("mji,mj->mi", R_WC[obs_kf], points_W[obs_pt] - c_W[obs_kf])
    z = np.maximum(p_C[:, 2], 1e-9)
    r = np.empty((len(p_C), 2))
    r[:, 0] = K[0, 0] * p_C[:, 0] / z + K[0, 2] - obs_uv[:, 0]
    r[:, 1] = K[1, 1] * p_C[:, 1] / z + K[1, 2] - obs_uv[:, 1]
    return p_C, r


def _robust_cost(r: np.ndarray, sigma_px: float, huber_px: float) -> tuple[float, np.ndarray]:
    """Huber cost (in units of sigma^2) and the IRLS weights of residuals ``r`` (M, 2)."""
    e = np.sqrt(np.sum(r * r, axis=1))
    w = np.ones(len(e))
    far = e > huber_px
    w[far] = huber_px / e[far]
    rho = np.where(far, 2.0 * huber_px * e - huber_px**2, e * e)
    return float(np.sum(rho)) / sigma_px**2, w / sigma_px**2


def _normal_blocks(p_C, R_WC, o_kf, s_kf, s_pt, w, r, n_f, n_p, K):
    """The normal equations' blocks of the observations (camera-frame points ``p_C``,
    residuals ``r``, weights ``w``): ``U`` (F, 6, 6) and ``g_c`` (F, 6) of the free keyframes
    (slot ``s_kf``, -1 if fixed), ``V`` (P, 3, 3) and ``g_p`` (P, 3) of the free points (slot
    ``s_pt``) and ``W`` (F, P, 6, 3), dense over the free keyframes."""
    z = p_C[:, 2]
    J_proj = np.zeros((len(z), 2, 3))
    J_proj[:, 0, 0] = K[0, 0] / z
    J_proj[:, 0, 2] = -K[0, 0] * p_C[:, 0] / z**2
    J_proj[:, 1, 1] = K[1, 1] / z
    J_proj[:, 1, 2] = -K[1, 1] * p_C[:, 1] / z**2
    J_pt = J_proj @ np.transpose(R_WC[o_kf], (0, 2, 1))  # (M, 2, 3)
    wJ_pt = w[:, None, None] * J_pt
    V = np.zeros((n_p, 3, 3))
    g_p = np.zeros((n_p, 3))
    np.add.at(V, s_pt, np.einsum("mai,maj->mij", J_pt, wJ_pt))
    np.add.at(g_p, s_pt, np.einsum("mai,ma->mi", wJ_pt, r))
    on = s_kf >= 0
    J_pose = np.concatenate((J_proj[on] @ _skew_rows(p_C[on]), -J_pt[on]), axis=2)  # (m, 2, 6)
    wJ_pose = w[on, None, None] * J_pose
    U = np.zeros((n_f, 6, 6))
    g_c = np.zeros((n_f, 6))
    np.add.at(U, s_kf[on], np.einsum("mai,maj->mij", J_pose, wJ_pose))
    np.add.at(g_c, s_kf[on], np.einsum("mai,ma->mi", wJ_pose, r[on]))
    Wd = np.zeros((n_f, n_p, 6, 3))
    np.add.at(Wd, (s_kf[on], s_pt[on]), np.einsum("mai,maj->mij", J_pose, wJ_pt[on]))
    return U, g_c, V, g_p, Wd


def _inertial_terms(chain, R_WC, c_W, v, a0, kf_slot, n_f):
    """The chain's whitened residuals (6 (N-1) + 3) and their Jacobian over ``[the free
    poses' perturbations (6 F), the velocities (3 N), a0 (3)]`` (the module's factors)."""
    nodes = chain.nodes
    n = len(nodes)
    dt = chain.dt_s[:, None]
    o = chain.body_origin_C
    p = c_W[nodes] + R_WC[nodes] @ o
    sp = chain.sigma_p_m[:, None]
    sv = chain.sigma_v_m_per_s[:, None]
    r_p = (p[1:] - p[:-1] - v[:-1] * dt - 0.5 * a0 * dt * dt - chain.dp_W) / sp
    r_v = (v[1:] - v[:-1] - a0 * dt - chain.dv_W) / sv
    parts = [np.column_stack((r_p, r_v)).reshape(-1), a0 / chain.accel_offset_sigma]
    if chain.v_prior_W is not None:
        parts.append(((v - chain.v_prior_W) / chain.v_prior_sigma[:, None]).reshape(-1))
    r = np.concatenate(parts)
    n_pose = 6 * n_f
    J = np.zeros((len(r), n_pose + 3 * n + 3))
    eye = np.eye(3)
    # d p_k / d theta_k = -R_WC [o]x, d p_k / d c_k = I (free keyframes only).
    dp_dth = -R_WC[nodes] @ _skew_rows(o[None])[0]
    slots = kf_slot[nodes]
    for e in range(n - 1):
        rows_p, rows_v = slice(6 * e, 6 * e + 3), slice(6 * e + 3, 6 * e + 6)
        for k, sign in ((e, -1.0), (e + 1, 1.0)):
            s = slots[k]
            if s >= 0:
                J[rows_p, 6 * s : 6 * s + 3] = sign * dp_dth[k] / sp[e]
                J[rows_p, 6 * s + 3 : 6 * s + 6] = sign * eye / sp[e]
        va, vb = n_pose + 3 * e, n_pose + 3 * e + 3
        J[rows_p, va : va + 3] = -dt[e] * eye / sp[e]
        J[rows_v, va : va + 3] = -eye / sv[e]
        J[rows_v, vb : vb + 3] = eye / sv[e]
        J[rows_p, -3:] = -0.5 * dt[e] ** 2 * eye / sp[e]
        J[rows_v, -3:] = -dt[e] * eye / sv[e]
    row = 6 * (n - 1)
    J[row : row + 3, -3:] = eye / chain.accel_offset_sigma
    if chain.v_prior_W is not None:
        for k in range(n):
            rows = slice(row + 3 + 3 * k, row + 6 + 3 * k)
            J[rows, n_pose + 3 * k : n_pose + 3 * k + 3] = eye / chain.v_prior_sigma[k]
    return r, J


def _reduced_system(U, V_inv, Wd, g_c, g_p):
    """The Schur complement ``S = U - W V^-1 W^T`` (6F, 6F) and, given the gradients, its
    right-hand side ``-g_c + W V^-1 g_p``."""
    n_f = len(U)
    Y = np.einsum("knab,nbc->knac", Wd, V_inv)
    S = -np.einsum("knac,mndc->kamd", Y, Wd).reshape(6 * n_f, 6 * n_f)
    for k in range(n_f):
        S[6 * k : 6 * k + 6, 6 * k : 6 * k + 6] += U[k]
    rhs = None
    if g_c is not None:
        rhs = -g_c.reshape(-1) + np.einsum("knac,nc->ka", Y, g_p).reshape(-1)
    return S, rhs


def _with_inertial(S, rhs, H_i, g_i):
    """The reduced system with the inertial factors' normal equations ``H_i`` (6F + E square)
    and gradient ``g_i`` added, their E extra unknowns appended."""
    n = len(H_i)
    S_full = np.zeros((n, n))
    S_full[: len(S), : len(S)] = S
    S_full += H_i
    if rhs is None:
        return S_full, None
    rhs_full = np.zeros(n)
    rhs_full[: len(rhs)] = rhs
    return S_full, rhs_full - g_i


def _solve_step(U, V, Wd, g_c, g_p, H_i=None, g_i=None):
    """The LM step ``(d_pose (F, 6), d_point (P, 3), d_extra (E,))`` of the (damped) normal
    equations, or None where singular (``d_extra`` empty without inertial factors)."""
    n_f = len(U)
    try:
        V_inv = np.linalg.inv(V)
        S, rhs = _reduced_system(U, V_inv, Wd, g_c, g_p)
        if H_i is not None:
            S, rhs = _with_inertial(S, rhs, H_i, g_i)
        dx = np.linalg.solve(S, rhs) if len(S) else np.zeros(0)
    except np.linalg.LinAlgError:
        return None
    dx_c = dx[: 6 * n_f].reshape(n_f, 6)
    dx_p = np.einsum("nab,nb->na", V_inv, -g_p - np.einsum("knac,ka->nc", Wd, dx_c))
    if not (np.all(np.isfinite(dx)) and np.all(np.isfinite(dx_p))):
        return None
    return dx_c, dx_p, dx[6 * n_f :]


def bundle_adjust(
    R_WC: np.ndarray,
    c_W: np.ndarray,
    points_W: np.ndarray,
    obs_kf: np.ndarray,
    obs_pt: np.ndarray,
    obs_uv: np.ndarray,
    free_kf: np.ndarray,
    free_pt: np.ndarray,
    K: np.ndarray,
    sigma_px: float = 1.0,
    huber_px: float = 2.0,
    iterations: int = 10,
    min_depth_m: float = 0.05,
    R_WC_prior: np.ndarray | None = None,
    rotation_prior_sigma_rad: float = 0.0,
    inertial: InertialChain | None = None,
) -> BundleResult:
    """Levenberg-Marquardt bundle adjustment of the free keyframes and points (module
    docstring).

    Args:
        R_WC, c_W: (K, 3, 3) and (K, 3) the keyframes' rotations and centres in W.
        points_W: (N, 3) the map points.
        obs_kf, obs_pt: (M,) the keyframe and point index of each observation.
        obs_uv: (M, 2) its pixel.
        free_kf, free_pt: (K,) and (N,) booleans: what is refined. Observations of points
            that are not free are left out (they would pull the poses to points that cannot
            move); a free point needs two observations or more.
        K: (3, 3) the pinhole intrinsics.
        sigma_px: the std of an observation's pixel (the cost's unit and the covariance's).
        huber_px: the Huber threshold on a residual's length, px.
        iterations: the most LM iterations (fewer when the cost stops decreasing).
        min_depth_m: a step that puts an observed point closer to (or behind) its camera is
            refused (rejected as a failed LM step).
        R_WC_prior, rotation_prior_sigma_rad: (K, 3, 3) a prior on each free keyframe's
            rotation (the gyro's: with far points a sideways translation and a turn look
            alike) with this std, rad; 0 for none. Its cost, ``|log(R_prior^T R)|^2 /
            sigma^2``, is added in the cost's unit.
        inertial: the IMU's factors between consecutive keyframes (:class:`InertialChain`),
            their whitened squares added to the cost; None for none.
    """
    R_WC = np.array(R_WC, float)
    c_W = np.array(c_W, float)
    points_W = np.array(points_W, float)
    obs_kf = np.asarray(obs_kf, int)
    obs_pt = np.asarray(obs_pt, int)
    obs_uv = np.asarray(obs_uv, float)
    free_kf = np.asarray(free_kf, bool)
    free_pt = np.asarray(free_pt, bool)
    if not (len(obs_kf) == len(obs_pt) == len(obs_uv)):
        raise ValueError("obs_kf, obs_pt and obs_uv must have one row per observation")
    if sigma_px <= 0 or huber_px <= 0:
        raise ValueError(f"sigma_px and huber_px must be > 0; got {sigma_px}, {huber_px}")

    # The observations of free points; a free point needs two of them.
    use = free_pt[obs_pt]
    count = np.bincount(obs_pt[use], minlength=len(points_W))
    free_pt = free_pt & (count >= 2)
    use = free_pt[obs_pt]
    o_kf, o_pt, o_uv = obs_kf[use], obs_pt[use], obs_uv[use]
    kf_idx = np.nonzero(free_kf)[0]
    pt_idx = np.nonzero(free_pt)[0]
    n_f = len(kf_idx)
    kf_slot = np.full(len(R_WC), -1)
    kf_slot[kf_idx] = np.arange(n_f)
    pt_slot = np.full(len(points_W), -1)
    pt_slot[pt_idx] = np.arange(len(pt_idx))
    s_kf, s_pt = kf_slot[o_kf], pt_slot[o_pt]
    n_p = len(pt_idx)

    use_prior = R_WC_prior is not None and rotation_prior_sigma_rad > 0
    if use_prior:
        R_prior = np.asarray(R_WC_prior, float)[kf_idx]
        prior_w = (sigma_px / rotation_prior_sigma_rad) ** 2 / sigma_px**2

    def prior_terms(R):
        """The rotation prior's residuals (F, 3) and cost."""
        if not use_prior:
            return np.zeros((n_f, 3)), 0.0
        e = np.array([rotation_log(R_prior[k].T @ R[kf_idx[k]]) for k in range(n_f)])
        return e, float(prior_w * np.sum(e * e))

    chain = inertial
    v = a0 = None
    if chain is not None:
        v = np.array(chain.v_W, float)
        a0 = np.zeros(3)

    def inertial_terms(R, c, v_, a0_):
        """The chain's residuals, Jacobian and cost (None, None, 0 without a chain)."""
        if chain is None:
            return None, None, 0.0
        r_i, J_i = _inertial_terms(chain, R, c, v_, a0_, kf_slot, n_f)
        return r_i, J_i, float(r_i @ r_i)

    p_C, r = _residuals(R_WC, c_W, points_W, o_kf, o_pt, o_uv, K)
    cost, w = _robust_cost(r, sigma_px, huber_px)
    e_prior, c_prior = prior_terms(R_WC)
    r_i, J_i, c_inertial = inertial_terms(R_WC, c_W, v, a0)
    cost += c_prior + c_inertial
    cost0 = cost
    nan_cov = np.full((n_f, 6, 6), np.nan)
    if not len(o_kf) or not n_p:
        return BundleResult(R_WC, c_W, points_W, cost0, cost0, 0, nan_cov, v, a0)

    lam = 1e-3
    done = 0
    for it in range(iterations):
        U, g_c, V, g_p, Wd = _normal_blocks(p_C, R_WC, o_kf, s_kf, s_pt, w, r, n_f, n_p, K)
        if use_prior:
            U[:, :3, :3] += prior_w * np.eye(3)[None]
            g_c[:, :3] += prior_w * e_prior
        H_i = g_i = None
        if chain is not None:
            H_i, g_i = J_i.T @ J_i, J_i.T @ r_i
        improvement = 0.0
        while lam <= 1e8:
            Vd = V + lam * (np.eye(3)[None] * np.diagonal(V, axis1=1, axis2=2)[:, :, None])
            Ud = U + lam * (np.eye(6)[None] * np.diagonal(U, axis1=1, axis2=2)[:, :, None])
            H_d = None if H_i is None else H_i + lam * np.diag(np.diag(H_i))
            step = _solve_step(Ud, Vd + 1e-9 * np.eye(3)[None], Wd, g_c, g_p, H_d, g_i)
            if step is None:
                lam *= 10.0
                continue
            dx_c, dx_p, dx_e = step
            R_new, c_new, X_new = R_WC.copy(), c_W.copy(), points_W.copy()
            for k in range(n_f):
                i = kf_idx[k]
                R_new[i] = R_WC[i] @ rotation_exp(dx_c[k, :3])
                c_new[i] = c_W[i] + dx_c[k, 3:]
            X_new[pt_idx] += dx_p
            v_new, a0_new = v, a0
            if chain is not None:
                v_new = v + dx_e[:-3].reshape(-1, 3)
                a0_new = a0 + dx_e[-3:]
            p_new, r_new = _residuals(R_new, c_new, X_new, o_kf, o_pt, o_uv, K)
            cost_new, w_new = _robust_cost(r_new, sigma_px, huber_px)
            e_new, c_new_prior = prior_terms(R_new)
            ri_new, Ji_new, ci_new = inertial_terms(R_new, c_new, v_new, a0_new)
            cost_new += c_new_prior + ci_new
            if cost_new < cost and np.all(p_new[:, 2] > min_depth_m):
                R_WC, c_W, points_W, v, a0 = R_new, c_new, X_new, v_new, a0_new
                p_C, r, w, e_prior, r_i, J_i = p_new, r_new, w_new, e_new, ri_new, Ji_new
                improvement = (cost - cost_new) / max(cost, 1e-12)
                cost = cost_new
                lam = max(lam / 10.0, 1e-7)
                break
            lam *= 10.0
        done = it + 1
        if improvement < 1e-6:
            break

    # The free poses' covariance: the undamped reduced system at the solution, unit weights.
    cov = nan_cov
    if n_f:
        w0 = np.full(len(p_C), 1.0 / sigma_px**2)
        U, _, V, _, Wd = _normal_blocks(p_C, R_WC, o_kf, s_kf, s_pt, w0, r, n_f, n_p, K)
        if use_prior:
            U[:, :3, :3] += prior_w * np.eye(3)[None]
        S, _ = _reduced_system(U, np.linalg.pinv(V), Wd, None, None)
        if chain is not None:
            S, _ = _with_inertial(S, None, J_i.T @ J_i, None)
        try:
            full = np.linalg.inv(S)
            if np.all(np.isfinite(full)) and np.all(np.diag(full) > 0):
                cov = np.array([full[6 * k : 6 * k + 6, 6 * k : 6 * k + 6] for k in range(n_f)])
        except np.linalg.LinAlgError:
            pass
    return BundleResult(R_WC, c_W, points_W, cost0, cost, done, cov, v, a0)


def position_sigma_m(covariance: np.ndarray) -> float:
    """The largest position std of a pose covariance ``[d_theta, d_c]`` (6, 6), m (inf if
    not finite)."""
    c = np.asarray(covariance, float)[3:, 3:]
    if not np.all(np.isfinite(c)):
        return math.inf
    ev = np.linalg.eigvalsh(0.5 * (c + c.T))
    return math.sqrt(max(ev[-1], 0.0))
