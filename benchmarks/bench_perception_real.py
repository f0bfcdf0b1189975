"""Perception on real images from real cameras with known geometry (installed packages only).

Stereo: for each rectified pair with ground-truth disparity, the two-view API
``match_and_triangulate`` (or, where the metric depth is unknown, ``match_keyframes`` with an
unbounded depth interval) with the defaults; printed: points returned, how many have a ground
truth, the share within 1 px of the true disparity, the median error, the wall time and the
process CPU time (medians of ``--repeats`` runs). The row "previous" runs the one-depth matcher
(one depth prior of 2 m for every corner, no epipolar search, no small-window refinement,
corners found on the half-size image) in the same run, for comparison.

Target detector: real photographs (scikit-image) pasted into real-photo backgrounds through a
perspective homography (tilted 0-60 deg about the vertical, 200 and 120 px wide), a quarter or
half hidden by another photograph; detections counted and checked against the true centre
(< 5 px). Negatives: look-alikes (the other half of the target's own photograph) and other
photographs, square-on and tilted; any detection is a false one. Plus the Oxford graffiti pair
(a real 30 deg change of viewpoint, true homography) from Debian's opencv-doc.

Data: scikit-image's wheel (Middlebury 2014 Motorcycle, photographs) and Debian's opencv-doc
(Middlebury 2006 Aloe, graffiti); a missing package is reported and its rows skipped.

Run: python benchmarks/bench_perception_real.py [--repeats N] [--write-docs]. Timings on a
shared 2-core machine vary by +-30 %: compare the rows of one run; ``uptime`` is printed with
them (``--write-docs``: the tables into this benchmark's section of docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict

import _report
import cv2
import numpy as np

from hapticnav.perception import real_data
from hapticnav.perception.camera_model import CameraIntrinsics
from hapticnav.perception.keyframes import Keyframe, detect_corners
from hapticnav.perception.matching import MatchParams, match_keyframes
from hapticnav.perception.target_detector import TargetDetector
from hapticnav.perception.two_view import match_and_triangulate

#: The matcher's options before the epipolar search (one depth for every corner).
PREVIOUS = {"lk_initial_guess": "depth_prior", "lk_refine_window_px": 0, "downscale": 2}


def _timed(function, repeats):
    """Result, median wall ms and median process CPU ms (all threads) of ``repeats`` calls."""
    wall, cpu, result = [], [], None
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        result = function()
        wall.append(1e3 * (time.perf_counter() - start))
        cpu.append(1e3 * (time.process_time() - start_cpu))
    return result, (float(np.median(wall)), float(np.median(cpu)))


def _row(table, name, variant, n_points, errors, ms):
    errors = errors[np.isfinite(errors)]
    within = 100.0 * np.mean(errors < 1.0) if len(errors) else float("nan")
    median = float(np.median(errors)) if len(errors) else float("nan")
    table.add(
        name, variant, n_points, len(errors), f"{within:.1f}", f"{median:.2f}", f"{ms[0]:.0f}",
        f"{ms[1]:.0f}",
    )  # fmt: skip


def stereo(report, repeats: int) -> None:
    table = report.table(
        [("data set", 44), ("matcher", 8), "points", "with truth", "% within 1 px",
         "median error px", "wall ms", "CPU ms"],
        title="Stereo pairs (defaults, no per-data-set option)",
    )  # fmt: skip
    cases = (
        (real_data.motorcycle, "K and K_2 (each camera's own)", True),
        (real_data.motorcycle, "K for both (doffs ignored)", False),
        (real_data.aloe, "", False),
    )
    for loader, label, own_intrinsics in cases:
        try:
            pair = loader()
        except real_data.DataUnavailable as error:
            table.add(loader.__name__, f"skipped: {error}", *[""] * 6)
            continue
        for variant, options in (("default", {}), ("previous", PREVIOUS)):
            if pair.depth_known:
                extra = {"K_2": pair.K_right} if own_intrinsics else {}

                def run(options=options, pair=pair, extra=extra):
                    return match_and_triangulate(
                        pair.left,
                        pair.right,
                        pair.K,
                        pair.X_WC_left,
                        pair.X_WC_right,
                        **extra,
                        **options,
                    )

                result, ms = _timed(run, repeats)
                errors = pair.disparity_errors_px(result.uv_1, result.uv_2)
                _row(table, f"{pair.name}, {label}", variant, len(result.p_W), errors, ms)
            else:
                intrinsics = CameraIntrinsics.from_matrix(
                    pair.K, pair.left.shape[1], pair.left.shape[0]
                )
                match_options = {k: v for k, v in options.items() if k != "downscale"}

                def run(
                    options=options, match_options=match_options, pair=pair, intrinsics=intrinsics
                ):
                    corners = detect_corners(pair.left, downscale=options.get("downscale", 1))
                    return match_keyframes(
                        Keyframe(0.0, pair.left, pair.X_WC_left, corners),
                        Keyframe(0.0, pair.right, pair.X_WC_right),
                        intrinsics,
                        MatchParams(**match_options),
                        depth_range_m=(0.1, np.inf),
                    )

                match, ms = _timed(run, repeats)
                errors = pair.disparity_errors_px(match.uv_1, match.uv_2)
                _row(
                    table,
                    f"{pair.name} (matches, depth unbounded)",
                    variant,
                    match.n_inliers,
                    errors,
                    ms,
                )


def _resized(image, side=240):
    scale = side / max(image.shape)
    return cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)


def _background(photo):
    image = cv2.resize(photo, (752, 480), interpolation=cv2.INTER_AREA)
    return (0.5 * image + 64).astype(np.uint8)


def target(report) -> None:
    title = "Target detector on real photographs (defaults)"
    try:
        photos = real_data.photographs()
    except real_data.DataUnavailable as error:
        report.note(f"\n{title}: skipped: {error}")
        return
    targets = ("astronaut", "coffee", "chelsea", "rocket")
    backgrounds = ("gravel", "grass", "brick")
    by = {"tilt deg": defaultdict(list), "width px": defaultdict(list)}
    by["hidden share"] = defaultdict(list)
    by["target"] = defaultdict(list)
    start = time.perf_counter()
    n_detect = 0
    for name in targets:
        picture = _resized(photos[name])
        detector = TargetDetector(picture)
        h, w = picture.shape
        centre = np.array([(w - 1) / 2, (h - 1) / 2, 1.0])
        for background in backgrounds:
            scene = _background(photos[background])
            for tilt in (0, 30, 45, 60):
                for width in (200, 120):
                    for hidden in (0.0, 0.25, 0.5):
                        quad = real_data.perspective_quad((w, h), (376, 240), width, tilt)
                        image, H = real_data.place_picture(scene, picture, quad)
                        image = real_data.occlude(image, quad, hidden, photos["camera"])
                        detection = detector.detect(image)
                        n_detect += 1
                        truth = H @ centre
                        error = (
                            np.inf
                            if detection is None
                            else float(np.linalg.norm(detection.center_uv - truth[:2] / truth[2]))
                        )
                        for key, value in (
                            ("tilt deg", tilt),
                            ("width px", width),
                            ("hidden share", hidden),
                            ("target", name),
                        ):
                            by[key][value].append((detection is not None, error))
    ms = 1e3 * (time.perf_counter() - start) / n_detect
    table = report.table(
        [("case", 12), ("value", 9), "scenes", "detected", "correct (< 5 px)",
         "median centre error px"],
        title=title,
    )  # fmt: skip
    for key, groups in by.items():
        for value, results in groups.items():
            detected = [e for found, e in results if found]
            correct = sum(e < 5.0 for e in detected)
            median = f"{np.median(detected):.2f}" if detected else "-"
            table.add(key, value, len(results), len(detected), correct, median)
    report.note(f"\n(mean detection time {ms:.1f} ms per 752 x 480 scene)")

    false, total = 0, 0
    for name in targets:
        full = photos[name]
        half = full.shape[1] // 2
        detector = TargetDetector(_resized(full[:, :half]))
        negatives = [_resized(full[:, half:])]
        negatives += [_resized(photos[o]) for o in targets + ("camera",) if o != name]
        for background in backgrounds:
            scene = _background(photos[background])
            for picture in negatives:
                for tilt in (0, 45):
                    quad = real_data.perspective_quad(picture.shape[::-1], (376, 240), 200, tilt)
                    image, _ = real_data.place_picture(scene, picture, quad)
                    total += 1
                    false += detector.detect(image) is not None
    report.note(
        f"\nNegatives (target: the left half of a photograph; scenes: its right half and "
        f"the other photographs): {false} false detections in {total} scenes"
    )
    try:
        pair = real_data.graffiti()
    except real_data.DataUnavailable as error:
        report.note(f"\ngraffiti skipped: {error}")
        return
    u0, v0, u1, v1 = 250, 170, 550, 470
    detection = TargetDetector(pair.image_1[v0:v1, u0:u1]).detect(pair.image_2)
    truth = pair.H_21 @ np.array([u0 + (u1 - u0 - 1) / 2, v0 + (v1 - v0 - 1) / 2, 1.0])
    if detection is None:
        report.note("\nGraffiti 1 -> 3 (real 30 deg change of viewpoint): not detected")
    else:
        error = np.linalg.norm(detection.center_uv - truth[:2] / truth[2])
        report.note(
            f"\nGraffiti 1 -> 3 (real 30 deg change of viewpoint): detected, "
            f"{detection.inliers} inliers, centre error {error:.2f} px"
        )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per stereo row")
    args, report = _report.parse(parser, __file__, argv)
    print(f"uptime: {os.popen('uptime').read().strip()}")
    stereo(report, max(1, args.repeats))
    target(report)
    print(f"\nuptime: {os.popen('uptime').read().strip()}")
    report.finish()


if __name__ == "__main__":
    main()
