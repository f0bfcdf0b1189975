"""Monocular perception on your own images: two posed grayscale images -> 3-D points -> map.

Uses only the public, Drake-free API of ``hapticnav.perception``:

1. ``match_and_triangulate(image_1, image_2, K, X_WC1, X_WC2)``: Shi-Tomasi corners of image 1,
   pyramidal Lucas-Kanade into image 2, USAC RANSAC on the epipolar constraint and the gate of
   the essential matrix known from the two poses, triangulation and filtering (behind, low
   parallax, > 5 m, near the floor);
2. ``OccupancyMap.insert_points(points, camera_position, time)``: the 10 cm cube map.

The inputs are ``examples/data/view_1.png``, ``view_2.png`` and ``poses.json`` (``K`` 3x3 in
px, ``X_WC1`` / ``X_WC2`` 4x4 world-from-camera, camera axes x right, y down, z forward),
rendered by ``make_perception_example_data.py``; replace them with your own. Run::

    python examples/perception_on_images.py [--data DIR] [--plot map.png]
"""

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from hapticnav.perception import CubeState, OccupancyMap, match_and_triangulate

DATA = Path(__file__).resolve().parent / "data"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DATA, help="folder with the two views")
    parser.add_argument("--plot", type=Path, default=Path("perception_example_map.png"))
    args = parser.parse_args(argv)

    poses = json.loads((args.data / "poses.json").read_text())
    K = np.array(poses["K"])
    X_WC1, X_WC2 = np.array(poses["X_WC1"]), np.array(poses["X_WC2"])
    image_1 = cv2.imread(str(args.data / "view_1.png"), cv2.IMREAD_GRAYSCALE)
    image_2 = cv2.imread(str(args.data / "view_2.png"), cv2.IMREAD_GRAYSCALE)

    result = match_and_triangulate(image_1, image_2, K, X_WC1, X_WC2)
    d = result.match.diagnostics
    print(
        f"corners {d.n_corners}, LK tracks {d.n_tracked}, forward-backward {d.n_fb_ok}, "
        f"RANSAC {d.n_ransac_inliers}, known-pose gate {d.n_gate_inliers}, "
        f"triangulated {len(result.p_W)}"
    )
    np.set_printoptions(precision=3, suppress=True)
    print("first points p_W (m):")
    print(result.p_W[:10])
    depth = np.linalg.norm(result.p_W - X_WC1[:3, 3], axis=1)
    print(f"median distance from camera 1: {np.median(depth):.3f} m")

    occupancy = OccupancyMap(cube_size=0.1)
    # Two insertions from two camera positions: a cube becomes OBSTACLE after 3 inliers from
    # distinct viewpoints, so one image pair gives OCCUPIED cubes (insert from more pairs).
    occupancy.insert_points(result.p_W, X_WC1[:3, 3], time_s=0.0)
    counts = {state.name: n for state, n in occupancy.counts().items() if n}
    print(f"map cubes by state: {counts}")
    _plot(occupancy, result.p_W, X_WC1, X_WC2, args.plot)
    print(f"wrote {args.plot}")


def _plot(occupancy, p_W, X_WC1, X_WC2, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(6, 5))
    axes = figure.add_subplot(projection="3d")
    colors = {CubeState.OCCUPIED: "tab:orange", CubeState.OBSTACLE: "tab:red"}
    for state, color in colors.items():
        c = occupancy.centers(state)
        if len(c):
            axes.scatter(c[:, 0], c[:, 1], c[:, 2], s=30, marker="s", c=color, label=state.name)
    axes.scatter(p_W[:, 0], p_W[:, 1], p_W[:, 2], s=2, c="k", label="points")
    cameras = np.array([X_WC1[:3, 3], X_WC2[:3, 3]])
    axes.scatter(cameras[:, 0], cameras[:, 1], cameras[:, 2], s=40, c="tab:blue", label="cameras")
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.set_zlabel("z (m)")
    axes.legend(loc="upper left")
    figure.tight_layout()
    figure.savefig(path, dpi=100)


if __name__ == "__main__":
    main()
