"""metrics.json's ``vo_map_scale`` (the VO map's scale against the truth over a run) and
``vo_takeoff_scale`` (the take-off's scale fit, from the VO's diagnostics)."""

import math

import numpy as np
import pytest

from hapticnav.analysis.odometry import VO_POSE_LOG, odometry_metrics, vo_map_scale
from hapticnav.common.labels import STATE_LABELS, XYZ, column_index
from hapticnav.common.run_schema import (
    POSE_MEASUREMENT_LABELS,
    TRUTH_LOG,
    VO_DIAGNOSTICS_LABELS,
    VO_DIAGNOSTICS_LOG,
)


def _logs(scale, initialised_at_s=2.0, distance_m=3.0):
    """A 10 s flight logged at 100 Hz: at rest until 1 s, then a straight leg of
    ``distance_m``; the VO posing at 30 Hz (held between poses) with its map ``scale`` times
    the truth about its first pose after its initialisation, static frames (at the start
    pose) before it."""
    t = np.arange(0.0, 10.0, 0.01)
    p = np.zeros((len(t), 3))
    p[:, 0] = distance_m * np.clip((t - 1.0) / 9.0, 0.0, 1.0)
    p[:, 2] = 0.1
    truth = np.zeros((len(t), len(STATE_LABELS)))
    truth[:, column_index(STATE_LABELS, *XYZ)] = p
    pose = np.zeros((len(t), len(POSE_MEASUREMENT_LABELS)))
    diag = np.zeros((len(t), len(VO_DIAGNOSTICS_LABELS)))
    col = {n: i for i, n in enumerate(POSE_MEASUREMENT_LABELS)}
    seq = 0
    t_capture = -1.0
    p_first = None
    for i, ti in enumerate(t):
        if ti - t_capture >= 1 / 30 - 1e-9:
            t_capture, seq = ti, seq + 1
            if ti < initialised_at_s:
                p_vo = p[0]  # a static frame
            else:
                p_first = p[i] if p_first is None else p_first
                p_vo = p_first + scale * (p[i] - p_first)
            pose[i, [col["x"], col["y"], col["z"]]] = p_vo
            pose[i, col["t_capture"]], pose[i, col["seq"]], pose[i, col["valid"]] = ti, seq, 1
        else:
            pose[i] = pose[i - 1]
        diag[i, VO_DIAGNOSTICS_LABELS.index("capture_s")] = t_capture
        diag[i, VO_DIAGNOSTICS_LABELS.index("n_initialisations")] = ti >= initialised_at_s
    return {TRUTH_LOG: truth, TRUTH_LOG + ".time": t, VO_POSE_LOG: pose, VO_DIAGNOSTICS_LOG: diag}


@pytest.mark.parametrize("scale", [0.97, 1.0, 1.02])
def test_the_map_scale_is_the_vos_displacement_over_the_truths(scale):
    assert vo_map_scale(_logs(scale)) == pytest.approx(scale, rel=1e-9)


def test_the_map_scale_needs_the_vo_initialised_and_half_a_metre_of_motion():
    assert math.isnan(vo_map_scale(_logs(0.97, initialised_at_s=20.0)))
    assert math.isnan(vo_map_scale(_logs(0.97, distance_m=0.4)))
    assert math.isnan(vo_map_scale({}))


@pytest.mark.parametrize("reading", [0.978, 1.3, math.nan])
def test_the_takeoffs_fit_is_reported_applied_or_refused_and_absent_before_it(reading):
    """The fit's reading is in metrics.json as the VO's diagnostics hold it at the end of the
    run, a refused one (beyond 20 %) too; a run whose fit was never made has no entry."""
    logs = _logs(0.978)
    logs[VO_DIAGNOSTICS_LOG][:, VO_DIAGNOSTICS_LABELS.index("takeoff_scale")] = math.nan
    logs[VO_DIAGNOSTICS_LOG][500:, VO_DIAGNOSTICS_LABELS.index("takeoff_scale")] = reading
    metrics = odometry_metrics(logs)
    assert metrics["vo_map_scale"] == pytest.approx(0.978, rel=1e-9)
    if math.isnan(reading):
        assert "vo_takeoff_scale" not in metrics
    else:
        assert metrics["vo_takeoff_scale"] == reading
