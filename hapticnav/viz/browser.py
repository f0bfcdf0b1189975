"""Screenshots of a saved Meshcat page in headless Chromium, and pixel counts by hue (no Drake).

Chromium renders Drake's Meshcat page with software WebGL (no GPU, no display). The flags keep it
off the network (``--disable-background-networking`` ...) and give each call a fresh profile;
``--virtual-time-budget`` lets the page load, build its scene and play its animation before the
screenshot is taken.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

#: Executables tried, in order, by :func:`find_chromium`.
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """Path of a Chromium executable (``$CHROMIUM`` first, then :data:`CHROMIUM_NAMES` on the
    PATH, then ``/usr/bin/chromium``), or None."""
    candidates = [os.environ.get("CHROMIUM", "")]
    candidates += [shutil.which(name) or "" for name in CHROMIUM_NAMES]
    candidates.append("/usr/bin/chromium")
    for path in candidates:
        if path and os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    return None


def screenshot(
    page: str | Path,
    out_png: str | Path,
    *,
    window_px: tuple[int, int] = (1000, 700),
    virtual_time_ms: int = 4000,
    timeout_s: float = 45.0,
    chromium: str | None = None,
) -> Path:
    """Opens ``page`` (a file path or a URL) in headless Chromium and writes a PNG screenshot.

    Raises:
        FileNotFoundError: no Chromium found.
        RuntimeError: Chromium failed or wrote no screenshot (its stderr tail in the message).
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("no chromium executable (apt-get install chromium)")
    url = str(page)
    if "://" not in url:
        url = Path(url).resolve().as_uri()
    out = Path(out_png).resolve()
    out.unlink(missing_ok=True)
    # Chromium's helper processes may still be writing the profile as it is removed.
    with tempfile.TemporaryDirectory(
        prefix="hapticnav-chromium-", ignore_cleanup_errors=True
    ) as profile:
        command = [
            exe,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            # Under load, without these two a screenshot hung about once in six here.
            "--disable-dev-shm-usage",
            "--run-all-compositor-stages-before-draw",
            f"--user-data-dir={profile}",
            f"--window-size={window_px[0]},{window_px[1]}",
            f"--virtual-time-budget={int(virtual_time_ms)}",
            f"--screenshot={out}",
            url,
        ]
        # Headless Chromium very rarely hangs on a page: one retry after a timeout.
        for attempt in range(2):
            try:
                proc = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s)
                break
            except subprocess.TimeoutExpired:
                if attempt == 1:
                    raise RuntimeError(
                        f"chromium timed out twice ({timeout_s} s) on {url}"
                    ) from None
    if not out.is_file():
        tail = "\n".join((proc.stderr or "").splitlines()[-5:])
        raise RuntimeError(f"chromium wrote no screenshot (exit {proc.returncode}): {tail}")
    return out


def read_rgb(png: str | Path) -> np.ndarray:
    """A PNG as an (H, W, 3) uint8 RGB array."""
    import cv2

    bgr = cv2.imread(str(png), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"not a readable image: {png}")
    return bgr[:, :, ::-1].copy()


def hue_deg(rgb) -> np.ndarray:
    """HSV hue in degrees [0, 360) of RGB values (..., 3) in 0-255 (0 for greys)."""
    rgb = np.asarray(rgb, dtype=float) / 255.0
    high = rgb.max(axis=-1)
    chroma = high - rgb.min(axis=-1)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    safe = np.where(chroma > 0, chroma, 1.0)
    hue = np.select(
        [chroma == 0, high == r, high == g],
        [0.0, ((g - b) / safe) % 6.0, (b - r) / safe + 2.0],
        (r - g) / safe + 4.0,
    )
    return 60.0 * hue


def hue_mask(
    rgb: np.ndarray,
    hue: float,
    *,
    tolerance_deg: float = 8.0,
    min_saturation: float = 0.4,
    min_value: float = 0.2,
) -> np.ndarray:
    """Pixels (H, W) bool of ``rgb`` (H, W, 3) uint8 of hue ``hue`` (deg) within
    ``tolerance_deg``, saturated and bright enough to be a drawn colour.

    Hue is what survives the browser's distance fog (a mix with grey keeps the hue and lowers
    the saturation) and the shading of points: compare with a reference colour's
    :func:`hue_deg`, not with RGB values."""
    rgb = np.asarray(rgb)
    value = rgb.max(axis=-1) / 255.0
    chroma = (rgb.max(axis=-1).astype(float) - rgb.min(axis=-1)) / 255.0
    saturation = np.where(value > 0, chroma / np.maximum(value, 1e-12), 0.0)
    distance = np.abs((hue_deg(rgb) - hue + 180.0) % 360.0 - 180.0)
    return (distance <= tolerance_deg) & (saturation >= min_saturation) & (value >= min_value)


def dominant_colour(rgb: np.ndarray, region=None, *, min_chroma: int = 60) -> np.ndarray:
    """The most frequent saturated colour (max - min channel >= ``min_chroma``) of ``rgb``
    within the bool mask ``region`` (default: everywhere), as 3 uint8; ValueError if none."""
    rgb = np.asarray(rgb)
    pixels = rgb.reshape(-1, 3) if region is None else rgb[np.asarray(region, bool)]
    pixels = pixels.astype(int)
    chroma = pixels.max(axis=1) - pixels.min(axis=1)
    pixels = pixels[chroma >= min_chroma]
    if len(pixels) == 0:
        raise ValueError("no saturated pixel in the region")
    values, counts = np.unique(pixels, axis=0, return_counts=True)
    return values[np.argmax(counts)].astype(np.uint8)
