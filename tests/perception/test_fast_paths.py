"""The perception's fast paths give the straightforward code's results to the bit, and the first
map update pays no one-time cost (speed itself is measured in benchmarks/bench_perception.py)."""

import math
import subprocess
import sys
import textwrap

import cv2
import numpy as np
import pytest

import hapticnav.perception.epipolar_search as epipolar_search
import hapticnav.perception.matching as matching
from hapticnav.perception.camera_model import CameraIntrinsics, look_at
from hapticnav.perception.epipolar_search import (
    REMAP_COLUMNS,
    SearchResult,
    _from_level,
    _normalised_patches,
    _offsets,
    _to_level,
    epipolar_segments,
    patch_norms,
    pyramid_level,
    search_segments,
)
from hapticnav.perception.keyframes import Keyframe, KeyframeBuffer
from hapticnav.perception.occupancy import CubeState
from hapticnav.perception.params import KeyframeParams, PerceptionParams
from hapticnav.perception.pipeline import PerceptionPipeline
from hapticnav.perception.synthetic import TexturedPlane, random_logo, render_planes, wall_plane

FIRST_UPDATE_SCRIPT = textwrap.dedent(
    """
    import sys
    import numpy as np
    from hapticnav.perception.camera_model import CameraIntrinsics, look_at
    from hapticnav.perception.pipeline import PerceptionPipeline
    from hapticnav.perception.synthetic import render_planes, wall_plane

    intrinsics = CameraIntrinsics.from_fov().scaled(0.5)
    planes = [wall_plane(x_m=2.5, y_range_m=(-2.5, 2.5), z_range_m=(0.0, 2.5), seed=3)]
    pipeline = PerceptionPipeline(intrinsics)
    frames = []
    for i in range(16):
        X_WC = look_at([0.0, -0.4 + 0.02 * i, 1.2], [2.5, 0.0, 1.2])
        frames.append((i / 30.0, render_planes(planes, intrinsics, X_WC)[0], X_WC))
    before = set(sys.modules)
    updated = [pipeline.process(t, gray, X_WC).map_updated for t, gray, X_WC in frames]
    print(any(updated), sorted(set(sys.modules) - before))
    """
)


def test_the_first_map_update_imports_no_module():
    """A module imported on first use (``np.median`` imports ``numpy.ma``, ~0.1 s) would stall
    a live flight's first keyframe pair: the pipeline's modules import everything up front."""
    out = subprocess.run(
        [sys.executable, "-c", FIRST_UPDATE_SCRIPT],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout.strip()
    assert out == "True []", out


# ---------------------------------------------------------------------------------------------
# Reference implementations: the straightforward code the fast paths replace, kept verbatim.


def reference_gray_float32(self) -> np.ndarray:
    """The straightforward :meth:`Keyframe.gray_float32`: a new array for every keyframe."""
    if self._gray_converted is not self.gray:
        self._gray_float32 = self.gray.astype(np.float32)
        self._gray_converted = self.gray
    return self._gray_float32


def reference_normalised_patches(image: np.ndarray, centres: np.ndarray, offsets: np.ndarray):
    """The straightforward :func:`_normalised_patches`: every sample in rows of
    ``REMAP_COLUMNS``, padded (a uint8 image's samples then made float32)."""
    m, n_pixels = len(centres), len(offsets)
    total = m * n_pixels
    # cv2.remap needs fewer than 2^15 rows and columns: lay the samples out in rows of
    # REMAP_COLUMNS and cut the padding off afterwards.
    rows = -(-total // REMAP_COLUMNS)
    map_x = np.zeros(rows * REMAP_COLUMNS, np.float32)
    map_y = np.zeros(rows * REMAP_COLUMNS, np.float32)
    map_x[:total] = (centres[:, None, 0] + offsets[None, :, 0]).reshape(-1)
    map_y[:total] = (centres[:, None, 1] + offsets[None, :, 1]).reshape(-1)
    sampled = cv2.remap(
        image,
        map_x.reshape(rows, REMAP_COLUMNS),
        map_y.reshape(rows, REMAP_COLUMNS),
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    patches = sampled.reshape(-1)[:total].reshape(m, n_pixels).astype(np.float32)
    patches -= patches.mean(axis=1, keepdims=True)
    norms = np.sqrt(np.einsum("ij,ij->i", patches, patches))
    patches /= np.maximum(norms, 1e-6)[:, None]
    return patches, norms


def reference_search_segments(
    level_from: np.ndarray,
    level_to: np.ndarray,
    level: int,
    pixels,
    segments,
    *,
    patch_px: int,
    step_px: float,
    min_ncc: float,
    min_margin: float = 0.0,
    min_contrast: float = 2.0,
    norms_to: np.ndarray | None = None,
) -> SearchResult:
    """The straightforward :func:`search_segments` (a Python loop finds the chunks, one flat
    index per sample pixel)."""
    uv = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    n = len(uv)
    best_uv = np.full((n, 2), np.nan)
    best_ncc = np.full(n, -np.inf)
    second_ncc = np.full(n, -np.inf)
    if n == 0:
        return SearchResult(best_uv, best_ncc, second_ncc, np.zeros(0, bool))
    h = patch_px // 2
    offsets = _offsets(patch_px)
    n_pixels = len(offsets)
    rows_to, cols_to = level_to.shape
    # Pointer-sized indices: a gather with int32 ones converts them first (~1.6x slower).
    flat_offsets = (offsets[:, 1] * cols_to + offsets[:, 0]).astype(np.intp)
    flat_to = level_to.reshape(-1)
    if norms_to is None:
        norms_to = patch_norms(level_to, patch_px)
    norms_flat = norms_to.reshape(-1)
    min_norm = min_contrast * math.sqrt(n_pixels)
    start = _to_level(segments.start_uv, level)
    end = _to_level(segments.end_uv, level)
    length = np.where(segments.valid, np.linalg.norm(end - start, axis=1), 0.0)
    n_samples = np.where(segments.valid, np.floor(length / step_px).astype(np.int64) + 2, 0)

    templates, norms = reference_normalised_patches(level_from, _to_level(uv, level), offsets)
    todo = np.flatnonzero(segments.valid & (norms >= min_norm))
    if len(todo) == 0:
        return SearchResult(best_uv, best_ncc, second_ncc, np.zeros(n, bool))
    # Chunks of corners with similar sample counts, bounded in size.
    todo = todo[np.argsort(n_samples[todo])]
    i = 0
    while i < len(todo):
        j = i + 1
        while j < len(todo) and (j - i + 1) * int(n_samples[todo[j]]) * n_pixels <= (
            epipolar_search.MAX_SAMPLES_PER_CHUNK
        ):
            j += 1
        chunk = todo[i:j]
        s_max = int(n_samples[chunk].max())
        k = np.arange(s_max, dtype=np.float64)
        # Sample k at fraction min(k step / length, 1); the last sample is the segment's end.
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.minimum(k[None, :] * step_px / length[chunk, None], 1.0)
        frac = np.where(np.isfinite(frac), frac, 0.0)
        centres = start[chunk, None, :] + frac[:, :, None] * (end - start)[chunk, None, :]
        # Integer centres whose whole patch lies inside the image.
        cu = np.clip(np.rint(centres[..., 0]), h, cols_to - 1 - h).astype(np.int32)
        cv = np.clip(np.rint(centres[..., 1]), h, rows_to - 1 - h).astype(np.int32)
        flat = cv.astype(np.intp) * cols_to + cu  # (C, S)
        patches = flat_to[flat[..., None] + flat_offsets]  # (C, S, P)
        dots = np.matmul(patches, templates[chunk][:, :, None])[..., 0]
        sample_norms = norms_flat[flat]
        scores = np.where(sample_norms >= min_norm, dots / np.maximum(sample_norms, 1e-6), -np.inf)
        scores[k[None, :] >= n_samples[chunk, None]] = -np.inf
        best = np.argmax(scores, axis=1)
        rows = np.arange(len(chunk))
        best_ncc[chunk] = scores[rows, best]
        # The runner-up: the best score farther than a patch from the best sample.
        near_best = np.abs(k[None, :] - best[:, None]) * step_px <= patch_px
        second_ncc[chunk] = np.max(np.where(near_best, -np.inf, scores), axis=1)
        best_uv[chunk] = _from_level(
            np.column_stack((cu[rows, best], cv[rows, best])).astype(np.float64), level
        )
        i = j
    found = np.isfinite(best_ncc) & (best_ncc >= min_ncc)
    # Distinctiveness: the best must beat the runner-up by ``min_margin`` of what is left to
    # a perfect score (1 - second): a repeated pattern along the segment is not trusted.
    second = np.maximum(second_ncc, -1.0)  # no runner-up: as distinct as can be
    with np.errstate(invalid="ignore"):
        found &= (best_ncc - second) >= min_margin * (1.0 - second)
    best_uv[~found] = np.nan
    return SearchResult(best_uv, best_ncc, second_ncc, found)


# ---------------------------------------------------------------------------------------------
# Inputs: random images and points, and a recorded sequence (a rendered flight past a wall with
# the target's logo).


def _same(a, b) -> bool:
    """Equal to the bit, NaN where NaN."""
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


def _same_search(a: SearchResult, b: SearchResult) -> bool:
    fields = ("uv", "ncc", "second_ncc", "found")
    return all(_same(getattr(a, name), getattr(b, name)) for name in fields)


@pytest.fixture(scope="module")
def flight():
    """Posed frames of the benchmark's scene: a textured wall 2.5 m away with a logo."""
    intrinsics = CameraIntrinsics.from_fov()
    logo = random_logo(240, 320, seed=11)
    pixel = 0.002
    centre = np.array([2.499, 0.3, 1.3])
    origin = centre + [0.0, pixel * (320 - 1) / 2, pixel * (240 - 1) / 2]
    planes = [
        wall_plane(x_m=2.5, y_range_m=(-2.5, 2.5), z_range_m=(0.0, 2.5), seed=3),
        TexturedPlane(logo, origin, [0.0, -1.0, 0.0], [0.0, 0.0, -1.0], pixel),
    ]
    frames = []
    for i in range(45):
        s = i / 44
        p_WC = np.array([0.3 * s, -0.6 + 1.2 * s, 1.2 + 0.1 * np.sin(3 * s)])
        X_WC = look_at(p_WC, [2.5, 0.5 * p_WC[1] + 0.1, 1.2])
        frames.append((i / 30.0, render_planes(planes, intrinsics, X_WC)[0], X_WC))
    return intrinsics, logo, frames


def test_patches_are_the_straightforward_ones_on_random_and_recorded_images(flight):
    intrinsics, _, frames = flight
    rng = np.random.default_rng(0)
    images = [rng.uniform(0, 255, (480, 752)).astype(np.float32)]
    images += [frames[k][1].astype(np.float32) for k in (0, 20, 44)]
    images += [frames[k][1] for k in (0, 44)]  # uint8, sampled as they are
    for trial in range(120):
        image = images[trial % len(images)]
        offsets = _offsets(int(rng.choice([3, 7, 9])))
        m = int(rng.integers(1, 700))
        centres = np.column_stack((rng.uniform(-5, 757, m), rng.uniform(-5, 485, m)))
        if trial % 3 == 0:
            centres = np.round(centres * 8) / 8  # on the remap's sub-pixel grid
        fast, reference = (
            _normalised_patches(image, centres, offsets),
            (reference_normalised_patches(image, centres, offsets)),
        )
        assert _same(fast[0], reference[0]) and _same(fast[1], reference[1])


def test_a_uint8_images_patches_are_its_float_copys_within_a_grey_level(flight):
    """``sample_patches`` of a uint8 image (no float copy of it) rounds each bilinear sample to
    a grey level: within half a level of the float32 copy's samples (within one level once
    each patch's mean, shifted by at most as much, is removed), so their NCC is ~1."""
    from hapticnav.perception.epipolar_search import patches_ncc, sample_patches

    _, _, frames = flight
    gray = frames[20][1]
    rng = np.random.default_rng(3)
    uv = np.column_stack((rng.uniform(5, 746, 400), rng.uniform(5, 474, 400)))
    exact = sample_patches(gray.astype(np.float32), uv, 9)
    rounded = sample_patches(gray, uv, 9)
    samples = [p * n[:, None] for p, n in (exact, rounded)]  # zero-mean grey levels
    assert np.max(np.abs(samples[0] - samples[1])) <= 1.0 + 1e-3
    textured = exact[1] > 9 * 5.0  # zero-mean RMS above 5 grey levels
    assert np.count_nonzero(textured) > 300
    assert np.min(patches_ncc(exact, rounded)[textured]) > 0.995


def test_a_leaving_keyframe_hands_its_float32_image_to_the_new_one():
    """The new keyframe converts into the leaving one's array (no fresh image-sized array a
    frame); the leaving one, if still held, converts its own image again."""
    rng = np.random.default_rng(2)
    images = [rng.integers(0, 255, (48, 64), dtype=np.uint8) for _ in range(3)]
    frames = [Keyframe(time_s=k, gray=image, X_WC=np.eye(4)) for k, image in enumerate(images)]
    buffer = KeyframeBuffer(capacity=2)
    buffer.add(frames[0])
    buffer.add(frames[1])
    array = frames[0].gray_float32()
    buffer.add(frames[2])
    assert frames[2].gray_float32() is array
    assert _same(array, images[2].astype(np.float32))
    assert _same(frames[0].gray_float32(), images[0].astype(np.float32))
    assert frames[0].gray_float32() is not array
    assert _same(frames[1].gray_float32(), images[1].astype(np.float32))


@pytest.mark.parametrize("max_samples", [epipolar_search.MAX_SAMPLES_PER_CHUNK, 20_000])
def test_the_epipolar_search_is_the_straightforward_one(flight, monkeypatch, max_samples):
    """On the recorded pairs (every corner searched, both directions) and on random pixels,
    with the default chunk bound and one that cuts the corners into many chunks."""
    from hapticnav.perception.keyframes import detect_corners

    monkeypatch.setattr(epipolar_search, "MAX_SAMPLES_PER_CHUNK", max_samples)
    intrinsics, _, frames = flight
    rng = np.random.default_rng(1)
    for a, b, level, depths in ((0, 4, 2, (0.1, 5.0)), (30, 12, 2, (0.5, math.inf)),
                                (10, 11, 1, (0.1, 5.0)), (44, 40, 3, (1.0, 3.0))):  # fmt: skip
        (_, gray_a, X_a), (_, gray_b, X_b) = frames[a], frames[b]
        level_a, level_b = pyramid_level(gray_a, level), pyramid_level(gray_b, level)
        corners = detect_corners(gray_a, downscale=2).astype(np.float64)
        pixels = np.concatenate((corners, rng.uniform([0, 0], [751, 479], (50, 2))))
        segments = epipolar_segments(intrinsics, X_a, X_b, pixels, depths)
        for patch, step, margin in ((7, 1.0, 0.1), (5, 0.5, 0.0), (9, 2.0, 0.3)):
            options = dict(patch_px=patch, step_px=step, min_ncc=0.5, min_margin=margin)
            fast = search_segments(level_a, level_b, level, pixels, segments, **options)
            reference = reference_search_segments(
                level_a, level_b, level, pixels, segments, **options
            )
            assert _same_search(fast, reference)
            assert 0 < np.count_nonzero(fast.found) < len(pixels)


def test_the_pipeline_gives_the_straightforward_codes_map_and_target(flight, monkeypatch):
    """The whole pipeline on the recorded flight, its fast paths against the straightforward
    code: the same map (cubes, counts, states), target estimate and diagnostics, frame by
    frame (the first pair's bootstrap searches every corner)."""
    intrinsics, logo, frames = flight

    # A buffer shorter than the flight (the leaving keyframes hand their arrays over) and a
    # search on every 3rd frame (enough rays on this short flight for an estimate).
    params = PerceptionParams(keyframes=KeyframeParams(capacity=20), target_every_n_frames=3)

    def run():
        pipeline = PerceptionPipeline(intrinsics, params, target_image=logo)
        diagnostics = []
        for t, gray, X_WC in frames:
            d = pipeline.process(t, gray, X_WC)
            d.ms_corners = d.ms_matching = d.ms_target = d.ms_total = 0.0
            diagnostics.append(d)
        return pipeline, diagnostics

    fast, fast_diagnostics = run()
    with monkeypatch.context() as patch:
        patch.setattr(epipolar_search, "_normalised_patches", reference_normalised_patches)
        patch.setattr(matching, "search_segments", reference_search_segments)
        patch.setattr(Keyframe, "gray_float32", reference_gray_float32)
        reference, reference_diagnostics = run()
    assert fast_diagnostics == reference_diagnostics
    assert any(d.bootstrapped for d in fast_diagnostics)
    assert sum(d.map_updated for d in fast_diagnostics) > 20 // params.map_every_n_frames
    for name in ("_codes", "_count", "_last_camera", "_time", "_state"):
        assert _same(getattr(fast.map, name), getattr(reference.map, name)), name
    assert fast.map.counts()[CubeState.OBSTACLE] > 100
    assert fast.target_estimate is not None
    assert _same(fast.target_estimate, reference.target_estimate)
