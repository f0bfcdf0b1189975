"""Port powers the blocks do not publish, computed from logged signals (numpy only).

Every power is ``force . velocity`` in W, positive *into* the block named (``docs/design.md``,
"Frames, units and signs").
All functions are vectorised over samples: arrays have a leading time axis ``N``.
"""

import numpy as np

from hapticnav.common.rotation import quaternion_matrices


def rotor_power(
    vehicle_state: np.ndarray,
    thrusts: np.ndarray,
    rotor_positions_B: np.ndarray,
    moment_ratios_m: np.ndarray,
) -> np.ndarray:
    """Mechanical power the four rotors deliver to the vehicle body, W (N,).

    Rotor ``i`` at ``r_i`` (body frame B) pushes with ``T_i`` along the body z axis ``z_W`` and
    twists with ``c_i T_i`` about it (Drake's ``Propeller``: thrust_ratio 1, moment_ratio
    ``c_i``)::

        P = sum_i T_i z_W . (v_WB + w_WB x R_WB r_i) + c_i T_i z_W . w_WB

    Args:
        vehicle_state: (N, 13) free-body states ``[q_wxyz, p_WB, w_WB, v_WB]``.
        thrusts: (N, 4) rotor thrusts, N (after saturation).
        rotor_positions_B: (4, 3) rotor positions in B, m.
        moment_ratios_m: (4,) signed drag-moment ratios ``c_i``, m.
    """
    x = np.asarray(vehicle_state, float)
    T = np.asarray(thrusts, float)
    R = quaternion_matrices(x[:, 0:4])
    w = x[:, 7:10]
    v = x[:, 10:13]
    z = R[:, :, 2]
    r_W = np.einsum("nij,kj->nki", R, np.asarray(rotor_positions_B, float))  # (N, 4, 3)
    v_points = v[:, None, :] + np.cross(w[:, None, :], r_W)
    linear = np.einsum("nk,nki,ni->n", T, v_points, z)
    spin = (T * np.asarray(moment_ratios_m, float)[None, :]).sum(axis=1) * np.einsum(
        "ni,ni->n", z, w
    )
    return linear + spin


def coupling_powers(F_c, x_r, v_r, x_v, v_v, stiffness: float, damping: float):
    """The viscoelastic coupling ``F_c = K_c (x_r - x_v) + B_c (v_r - v_v)`` as a two-port.

    The coupling pulls the virtual slave with ``F_c`` and (as the reaction the paper's Fig. 9
    draws) the vehicle with ``-F_c``, so the powers into the coupling element are::

        P_slave_side   = -F_c . v_v      (= minus the slave's coupling-port power at s_c = 1)
        P_vehicle_side =  F_c . v_r
        stored         = K_c |x_r - x_v|^2 / 2
        dissipation    = B_c |v_r - v_v|^2          (negative for an active, negative damper)

    Returns ``(P_slave_side, P_vehicle_side, stored, dissipation)``, each (N,).
    """
    F_c = np.asarray(F_c, float)
    e = np.asarray(x_r, float) - np.asarray(x_v, float)
    de = np.asarray(v_r, float) - np.asarray(v_v, float)
    p_slave = -np.einsum("ni,ni->n", F_c, np.asarray(v_v, float))
    p_vehicle = np.einsum("ni,ni->n", F_c, np.asarray(v_r, float))
    stored = 0.5 * stiffness * np.einsum("ni,ni->n", e, e)
    dissipation = damping * np.einsum("ni,ni->n", de, de)
    return p_slave, p_vehicle, stored, dissipation


def cumulative(t: np.ndarray, power: np.ndarray) -> np.ndarray:
    """Trapezoidal running integral of ``power`` over the samples ``t``, starting at 0, J."""
    t = np.asarray(t, float)
    p = np.asarray(power, float)
    out = np.zeros_like(p)
    if len(p) > 1:
        out[1:] = np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t))
    return out
