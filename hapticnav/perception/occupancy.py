"""Sparse 3-D occupancy map of cubes with the paper's five states.

Paper, "3-D Occupancy Map": the workspace is discretised into cubes of equal edge (10 cm, the
smallest half-dimension of the 50 x 50 x 20 cm vehicle). Each cube stores the number of inliers
(3-D triangulated points) that fell into it, the last camera position from which an inlier was
found, and its state FREE / OCCUPIED / OBSTACLE / IGNORED / TARGET. A cube becomes OCCUPIED at its
first inlier and OBSTACLE when the count reaches a threshold; "the last camera position is
required in case of hovering to prevent the same image features from generating several wrong
inliers". A sparse representation is used "together with a spatial/temporal vanishing
criterion" based on the distance from the vehicle and the time since the last update.

Storage: parallel numpy arrays sorted by a 63-bit integer code of the cube key
``k = floor(p / cube_size)`` (21 bits per axis, so keys are limited to +-2^20 cubes, i.e.
+-104 km at 10 cm). Lookups are ``np.searchsorted``; an insertion is ``np.unique`` over the
points' codes plus one merge, with no Python loop over points or cubes. Only non-FREE cubes are
stored: FREE means "absent".

Counting rule (our precise reading of the paper): points are processed as one batch per camera
position. Each cube hit by the batch counts at most one inlier (the batch comes from one camera
position, and a second point from that same position is by the paper's rule "from the same
camera position as the last one"), and none if the cube's last counting camera position is
within ``same_viewpoint_m`` of the batch's. Any hit (counted or not) refreshes the cube's time.

Free-space evidence (our addition; the paper's map only ever adds evidence, so a cube made from
points triangulated with a wrong relative pose, too short or too long, stays for good). The ray
from the batch's camera position to each of its points crosses cubes that are therefore free:
each stored OCCUPIED or OBSTACLE cube such a ray crosses, up to ``free_space_margin_m`` short of
its point (the point's depth uncertainty, so a surface is not carved by its own noisy points),
counts one *miss* per batch, under the same viewpoint guard as the hits (its last missing camera
position), unless the batch also hits it or one of its 26 neighbours (a hit overrides a miss, as
in OctoMap, Hornung et al. 2013; the neighbours, because a ray that grazes a surface on its way
to a point of it crosses the surface's cubes next to the point's). A cube whose misses exceed
its inliers by ``free_space_excess`` when a ray misses it is removed (FREE) if it is OBSTACLE:
later inliers start it afresh. OCCUPIED cubes gather misses but stay: they do not repel, and a
true surface cube still OCCUPIED may yet collect its inliers (removing them too lost recall in
replayed flights, docs/perception.md). The rays (one per hit cube) are sampled every cube edge,
vectorised over all of them (no loop over points or cubes), and only stored cubes are looked up.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from hapticnav.common.arrays import as_points, as_vector
from hapticnav.common.errors import (
    check_fields,
    check_finite,
    check_int,
    check_interval,
    check_nonnegative,
    check_positive,
    dotted,
)


class CubeState(enum.IntEnum):
    """State of an occupancy cube (paper, 3-D Occupancy Map)."""

    FREE = 0  # nothing seen (not stored)
    OCCUPIED = 1  # at least one inlier, fewer than the threshold
    OBSTACLE = 2  # inlier count reached the threshold: repels the vehicle
    IGNORED = 3  # on an observation ray of the target: kept free for the way to it
    TARGET = 4  # the cube of the localised target: attracts the vehicle


@dataclass
class OccupancyParams:
    """Parameters of :class:`OccupancyMap`."""

    # Cube edge, m (paper: 10 cm, the smallest half-dimension of the 50x50x20 cm vehicle;
    # "should be less than half the size of the vehicle along any direction").
    cube_size_m: float = 0.10
    # Inliers (from distinct viewpoints) at which an OCCUPIED cube becomes OBSTACLE (the paper
    # gives no number; 3 distinct viewpoints reject isolated mismatches while a wall in view
    # for ~1 s at 30 Hz reaches it).
    obstacle_threshold: int = 3
    # A point whose camera position is within this of the cube's last counting camera
    # position is not counted, m (paper: "in case of hovering to prevent the same image
    # features from generating several wrong inliers"; 5 cm is a third of the 15 cm baseline).
    same_viewpoint_m: float = 0.05
    # Cubes whose centre is farther than this from the vehicle are dropped by vanish(), m
    # (paper, spatial vanishing; 8 m keeps the 5 m triangulation range plus margin; inf = off).
    vanish_distance_m: float = 8.0
    # Cubes not refreshed for longer than this are dropped by vanish(), s (paper, temporal
    # vanishing; inf = off, the default for a small indoor room with a good odometry).
    vanish_age_s: float = math.inf
    # Radius of the target's own surface around the localised target, m: OCCUPIED and
    # OBSTACLE cubes within it become IGNORED when the target is set (and, being IGNORED, are
    # not raised again), since the textured target image is triangulated like any surface but
    # is where the vehicle is sent, not an obstacle. 0.75 m covers the default 1 m x 1 m plate
    # (half-diagonal 0.71 m); set it to your target's size (0 = off). The paper's IGNORED rays
    # keep the way free; this keeps the goal itself free.
    target_clear_radius_m: float = 0.75
    # Points within this of the room's known walls or ceiling, or beyond them, are not
    # mapped, m (given the room's size: ``PerceptionPipeline(room_size_m=...)``; inf = keep
    # every point). The paper discards the points close to the floor, a known surface; the
    # same holds for the rest of the known workspace, whose walls the safety layer's geofence
    # keeps the vehicle off: mapped, a textured wall would repel twice, and its cubes beside
    # the target would push the vehicle back from the goal in front of it. 0.2 m is two
    # cubes: a wall point's depth error (``triangulation.max_range_error_m``) plus a cube.
    wall_margin_m: float = 0.2
    # Free-space evidence (ours; the paper's map has none, see the module docstring): an
    # OBSTACLE cube whose misses (rays from distinct viewpoints through it to points beyond
    # it) exceed its inliers by this many is removed (0 = off: the paper's map).
    # 2, measured on replayed flights (docs/perception.md): 1 also removes real cubes that a
    # few rays graze at an obstacle's edge (recall falls), 4 leaves more phantoms.
    free_space_excess: int = 2
    # Rays carve only up to this short of their point, m: a triangulated point's depth error
    # (``triangulation.max_range_error_m``, 0.1 m) plus a cube, so a surface is not carved by
    # the rays to its own noisy points (inf = no ray carves). A batch also never misses the
    # cubes it hits nor their 26 neighbours, which guards a surface seen at a grazing angle.
    free_space_margin_m: float = 0.2

    def validate(self, prefix: str = "occupancy") -> None:
        """Check every value; raises ConfigError naming ``prefix.field``, value and range."""
        check_positive(dotted(prefix, "cube_size_m"), self.cube_size_m)
        check_int(dotted(prefix, "obstacle_threshold"), self.obstacle_threshold, 1)
        check_int(dotted(prefix, "free_space_excess"), self.free_space_excess, 0)
        names = ("same_viewpoint_m", "target_clear_radius_m")
        check_fields(check_nonnegative, prefix, self, names)
        for name in ("wall_margin_m", "free_space_margin_m"):
            check_interval(dotted(prefix, name), getattr(self, name), at_least=0, inf=True)
        for name in ("vanish_distance_m", "vanish_age_s"):
            check_interval(dotted(prefix, name), getattr(self, name), above=0, inf=True)


_BITS = 21
_OFFSET = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1
_STATES = tuple(CubeState)
#: Code differences of a cube's 27-neighbourhood (itself and its 26 neighbours): the codes are
#: linear in the keys, so ``code + offset`` is the neighbour's code (keys within range).
_NEIGHBOUR_OFFSETS = np.array(
    [
        (dx << (2 * _BITS)) + (dy << _BITS) + dz
        for dx in (-1, 0, 1)
        for dy in (-1, 0, 1)
        for dz in (-1, 0, 1)
    ],
    np.int64,
)


def _encode(keys: np.ndarray) -> np.ndarray:
    """63-bit codes (N,) int64 of integer cube keys (N, 3); ValueError if out of range."""
    if keys.size and (keys.min() < -_OFFSET or keys.max() >= _OFFSET):
        raise ValueError(
            f"cube keys must lie in [-{_OFFSET}, {_OFFSET}); got range "
            f"[{int(keys.min())}, {int(keys.max())}] (points too far from the origin)"
        )
    shifted = keys + _OFFSET
    return (shifted[:, 0] << (2 * _BITS)) | (shifted[:, 1] << _BITS) | shifted[:, 2]


def _decode(codes: np.ndarray) -> np.ndarray:
    """Integer cube keys (N, 3) int64 of codes (N,)."""
    return (
        np.column_stack(((codes >> (2 * _BITS)) & _MASK, (codes >> _BITS) & _MASK, codes & _MASK))
        - _OFFSET
    )


class OccupancyMap:
    """Sparse occupancy map of cubes (see the module docstring for the rules).

    Args:
        params: map parameters (default :class:`OccupancyParams`).
        cube_size: shortcut to override ``params.cube_size_m``, m.

    Attributes:
        params: the parameters in use.
        version: incremented on every change, so consumers can cache derived data.
    """

    def __init__(self, params: OccupancyParams | None = None, *, cube_size: float | None = None):
        if params is None:
            params = OccupancyParams()
        if not isinstance(params, OccupancyParams):
            raise ValueError(f"params must be OccupancyParams; got {type(params)}")
        if cube_size is not None:
            check_positive("cube_size", cube_size)
            params = OccupancyParams(**{**params.__dict__, "cube_size_m": cube_size})
        self.params = params
        self.version = 0
        self._codes = np.zeros(0, np.int64)  # sorted, unique
        self._count = np.zeros(0, np.int64)  # inliers counted
        self._last_camera = np.zeros((0, 3))  # last counting camera position, m (NaN: none)
        self._time = np.zeros(0)  # last update time, s
        self._state = np.zeros(0, np.int8)
        self._miss = np.zeros(0, np.int64)  # misses counted (free-space evidence)
        self._last_miss_camera = np.zeros((0, 3))  # last missing camera position, m (NaN: none)
        self.last_carved = 0  # cubes removed by the free-space evidence of the last insert
        self._cache_version = -1
        self._cache: dict = {}
        self._target_point: np.ndarray | None = None  # the estimate given to set_target
        self._read_only = False  # a snapshot (see snapshot())

    # ------------------------------------------------------------------ basics
    @property
    def cube_size(self) -> float:
        """Cube edge, m."""
        return self.params.cube_size_m

    def __len__(self) -> int:
        """Number of stored (non-FREE) cubes."""
        return len(self._codes)

    def snapshot(self) -> OccupancyMap:
        """A read-only copy (same version number): its mutators raise, and ``copy.deepcopy``
        returns it as it is (it never changes, so sharing it is safe). The perception block
        publishes its map as snapshots: Drake copies a system's abstract state at each of its
        unrestricted updates, and a map of a few thousand cubes costs a deep copy each time."""
        other = self.copy()
        other._read_only = True
        return other

    @property
    def read_only(self) -> bool:
        """True for a :meth:`snapshot`."""
        return self._read_only

    def __deepcopy__(self, memo):
        return self if self._read_only else self.copy()

    def _check_writable(self, method: str) -> None:
        if self._read_only:
            raise ValueError(
                f"OccupancyMap.{method}: this map is a read-only snapshot (e.g. the perception "
                "block's map output); change a copy() of it"
            )

    def copy(self) -> OccupancyMap:
        """Independent deep copy (same version number), writable."""
        other = OccupancyMap(OccupancyParams(**self.params.__dict__))
        other.version = self.version
        other._codes = self._codes.copy()
        other._count = self._count.copy()
        other._last_camera = self._last_camera.copy()
        other._time = self._time.copy()
        other._state = self._state.copy()
        other._miss = self._miss.copy()
        other._last_miss_camera = self._last_miss_camera.copy()
        other.last_carved = self.last_carved
        if self._target_point is not None:
            other._target_point = self._target_point.copy()
        return other

    def keys(self, points_W) -> np.ndarray:
        """Integer cube keys (N, 3) int64 ``floor(p / cube_size)`` of points (N, 3) m."""
        points = as_points(points_W, "points_W")
        return np.floor(points / self.cube_size).astype(np.int64)

    def key_centers(self, keys) -> np.ndarray:
        """Centres (N, 3) m of integer cube keys (N, 3): ``(key + 0.5) * cube_size``."""
        keys = np.asarray(keys, dtype=np.int64).reshape(-1, 3)
        return (keys + 0.5) * self.cube_size

    def _touch(self) -> None:
        self.version += 1

    def _lookup(self, codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Indices into the storage of ``codes`` and a mask of those found."""
        index = np.searchsorted(self._codes, codes)
        index_clipped = np.minimum(index, max(len(self._codes) - 1, 0))
        found = (index < len(self._codes)) & (
            self._codes[index_clipped] == codes if len(self._codes) else False
        )
        return index_clipped, np.asarray(found, bool)

    def _append(self, codes, count, last_camera, time, state) -> None:
        """Add new cubes (codes not yet stored, unique) and restore the sort order."""
        if len(codes) == 0:
            return
        all_codes = np.concatenate((self._codes, codes))
        order = np.argsort(all_codes, kind="stable")
        self._codes = all_codes[order]
        self._count = np.concatenate((self._count, count))[order]
        self._last_camera = np.concatenate((self._last_camera, last_camera))[order]
        self._time = np.concatenate((self._time, time))[order]
        self._state = np.concatenate((self._state, state))[order]
        self._miss = np.concatenate((self._miss, np.zeros(len(codes), np.int64)))[order]
        missing = np.full((len(codes), 3), np.nan)
        self._last_miss_camera = np.concatenate((self._last_miss_camera, missing))[order]

    def _remove(self, remove_mask: np.ndarray) -> int:
        keep = ~remove_mask
        removed = int(np.count_nonzero(remove_mask))
        if removed:
            self._codes = self._codes[keep]
            self._count = self._count[keep]
            self._last_camera = self._last_camera[keep]
            self._time = self._time[keep]
            self._state = self._state[keep]
            self._miss = self._miss[keep]
            self._last_miss_camera = self._last_miss_camera[keep]
        return removed

    # ------------------------------------------------------------------ updates
    def insert_points(self, points_W, p_WC, time_s: float, fill_W=None) -> int:
        """Insert triangulated inlier points seen from camera position ``p_WC``.

        Args:
            points_W: (N, 3) world points, m.
            p_WC: (3,) camera position (the newest keyframe's), m.
            time_s: time of the observation, s.
            fill_W: optional (M, 3) world points on the surfaces between them
                (:func:`~hapticnav.perception.surface_fill.surface_samples`): their cubes are
                counted like the points' (once per call with them), but no ray is cast to
                them, so an interpolated surface carves no free space.

        Returns:
            The number of counted inliers: cubes whose count was incremented (at most one per
            cube per call; none for cubes last counted from within ``same_viewpoint_m``).
            FREE -> OCCUPIED at the first inlier, -> OBSTACLE when the count reaches
            ``obstacle_threshold``; IGNORED and TARGET cubes are left as they are. The rays
            from ``p_WC`` to the points then count misses (free-space evidence, see the module
            docstring); ``last_carved`` is the number of cubes they removed.
        """
        self._check_writable("insert_points")
        points_W = as_points(points_W, "points_W")
        point_codes = _encode(self.keys(points_W))
        codes = point_codes
        if fill_W is not None:
            fill_codes = _encode(self.keys(as_points(fill_W, "fill_W")))
            codes = np.concatenate((point_codes, fill_codes))
        p_WC = as_vector(p_WC, "p_WC")
        check_finite("time_s", time_s)
        time_s = float(time_s)
        self.last_carved = 0
        if len(codes) == 0:
            return 0
        codes = np.unique(codes)
        index, found = self._lookup(codes)
        threshold = self.params.obstacle_threshold

        # Existing cubes.
        existing = index[found]
        states = self._state[existing]
        mutable = (states == CubeState.OCCUPIED) | (states == CubeState.OBSTACLE)
        mutable |= states == CubeState.FREE
        existing = existing[mutable]
        last = self._last_camera[existing]
        with np.errstate(invalid="ignore"):
            moved = ~(np.linalg.norm(last - p_WC, axis=1) <= self.params.same_viewpoint_m)
        counted = existing[moved]
        self._time[existing] = time_s
        self._count[counted] += 1
        self._last_camera[counted] = p_WC
        self._state[counted] = np.where(
            self._count[counted] >= threshold, CubeState.OBSTACLE, CubeState.OCCUPIED
        ).astype(np.int8)

        # New cubes.
        new_codes = codes[~found]
        n_new = len(new_codes)
        self._append(
            new_codes,
            np.ones(n_new, np.int64),
            np.tile(p_WC, (n_new, 1)),
            np.full(n_new, time_s),
            np.full(n_new, CubeState.OBSTACLE if threshold <= 1 else CubeState.OCCUPIED, np.int8),
        )
        n_counted = len(counted) + n_new
        if len(existing) or n_new:
            self._touch()
        if len(point_codes):
            _, first = np.unique(point_codes, return_index=True)
            self.last_carved = self._count_misses(points_W[first], p_WC, codes)
        return n_counted

    def _count_misses(self, points_W: np.ndarray, p_WC: np.ndarray, hit_codes) -> int:
        """Count the misses of the rays from ``p_WC`` to ``points_W`` (one point per hit cube,
        whose sorted unique codes are ``hit_codes``) and remove the OBSTACLE cubes missed now
        that have ``free_space_excess`` more misses than inliers."""
        excess = self.params.free_space_excess
        if excess <= 0 or not math.isfinite(self.params.free_space_margin_m):
            return 0
        missed = self._add_misses(points_W, p_WC, hit_codes)
        carved = np.zeros(len(self._codes), bool)
        carved[missed] = (self._state[missed] == CubeState.OBSTACLE) & (
            self._miss[missed] - self._count[missed] >= excess
        )
        removed = self._remove(carved)
        if removed:
            self._touch()
        return removed

    def _add_misses(self, points_W: np.ndarray, p_WC: np.ndarray, hit_codes) -> np.ndarray:
        """One miss for each stored OCCUPIED or OBSTACLE cube a ray crosses (rays to one cube
        cross nearly the same cubes, hence one ray per hit cube), except the cubes hit and
        their 26 neighbours and those last missed from within ``same_viewpoint_m``; returns
        the indices of the cubes missed."""
        none = np.zeros(0, np.int64)
        if len(self._codes) == 0:
            return none
        rays = points_W - p_WC
        distance = np.sqrt(np.einsum("ij,ij->i", rays, rays))
        lengths = distance - self.params.free_space_margin_m
        carving = lengths > 0.0
        if not np.any(carving):
            return none
        step = self.cube_size
        lengths = lengths[carving] / step  # in cube edges, as the samples below
        unit = rays[carving] / distance[carving, None]
        # Samples 0, 1, ... cube edges along each ray and its end (in place: few temporaries).
        n_steps = np.ceil(lengths).astype(np.int64) + 1
        fraction = np.arange(int(n_steps.sum()), dtype=np.float64)
        fraction -= np.repeat(np.cumsum(n_steps) - n_steps, n_steps)
        np.minimum(fraction, np.repeat(lengths, n_steps), out=fraction)
        samples = np.repeat(unit, n_steps, axis=0)
        samples *= fraction[:, None]
        samples += p_WC / step
        np.floor(samples, out=samples)
        index, found = self._lookup(_encode(samples.astype(np.int64)))
        crossed = np.zeros(len(self._codes), bool)  # a mask: no sort of the samples
        crossed[index[found]] = True
        states = self._state
        crossed &= (states == CubeState.OCCUPIED) | (states == CubeState.OBSTACLE)
        crossed = np.flatnonzero(crossed)
        # A hit overrides a miss, in the hit cube and its 26 neighbours.
        around = (self._codes[crossed, None] + _NEIGHBOUR_OFFSETS).ravel()
        hit = np.searchsorted(hit_codes, around)
        hit = hit_codes[np.minimum(hit, len(hit_codes) - 1)] == around
        crossed = crossed[~hit.reshape(-1, len(_NEIGHBOUR_OFFSETS)).any(axis=1)]
        offset = self._last_miss_camera[crossed] - p_WC
        with np.errstate(invalid="ignore"):  # NaN: never missed
            near = np.einsum("ij,ij->i", offset, offset) <= self.params.same_viewpoint_m**2
        crossed = crossed[~near]
        self._miss[crossed] += 1
        self._last_miss_camera[crossed] = p_WC
        return crossed

    def set_state(self, points_W, state: CubeState, time_s: float = 0.0) -> None:
        """Set the cubes containing ``points_W`` (N, 3) m to ``state`` (bulk; e.g. ground truth).

        FREE removes the cubes. Other states keep the stored count and camera position of
        existing cubes (new cubes get count 0) and set their time to ``time_s`` s.
        """
        self._check_writable("set_state")
        state = CubeState(state)
        codes = np.unique(_encode(self.keys(points_W)))
        check_finite("time_s", time_s)
        time_s = float(time_s)
        if len(codes) == 0:
            return
        index, found = self._lookup(codes)
        if state == CubeState.FREE:
            mask = np.zeros(len(self._codes), bool)
            mask[index[found]] = True
            if self._remove(mask):
                self._touch()
            return
        self._state[index[found]] = state
        self._time[index[found]] = time_s
        new_codes = codes[~found]
        n_new = len(new_codes)
        self._append(
            new_codes,
            np.zeros(n_new, np.int64),
            np.full((n_new, 3), np.nan),
            np.full(n_new, time_s),
            np.full(n_new, state, np.int8),
        )
        self._touch()

    def _set_codes(self, codes: np.ndarray, state: CubeState, time_s: float) -> None:
        index, found = self._lookup(codes)
        self._state[index[found]] = state
        self._time[index[found]] = time_s
        n_new = int(np.count_nonzero(~found))
        self._append(
            codes[~found],
            np.zeros(n_new, np.int64),
            np.full((n_new, 3), np.nan),
            np.full(n_new, time_s),
            np.full(n_new, state, np.int8),
        )

    def set_target(self, p_W_target, ray_origins_W, ray_dirs_W, time_s: float) -> None:
        """Mark the target cube TARGET and the cubes along the observation rays IGNORED.

        Args:
            p_W_target: (3,) estimated target position, m. Its cube becomes TARGET whatever its
                state; any previous TARGET cube is cleared (FREE), so there is one TARGET cube.
            ray_origins_W: (M, 3) observation ray origins (camera positions), m.
            ray_dirs_W: (M, 3) ray directions in W (any non-zero length).
            time_s: time, s.

        Each ray is sampled from its origin up to its closest approach to the target every
        quarter cube edge; the cubes of the samples, except the target cube, become IGNORED
        (paper: "all the cubes laying along these optical rays are set to IGNORED"; a path
        free to the target). OCCUPIED and OBSTACLE cubes whose centre lies within
        ``params.target_clear_radius_m`` of the target (its own surface) become IGNORED too.
        """
        self._check_writable("set_target")
        target = as_vector(p_W_target, "p_W_target")
        origins = as_points(ray_origins_W, "ray_origins_W")
        dirs = as_points(ray_dirs_W, "ray_dirs_W")
        check_finite("time_s", time_s)
        time_s = float(time_s)
        if len(origins) != len(dirs):
            raise ValueError(
                f"ray_origins_W and ray_dirs_W must have the same length; got {len(origins)} "
                f"and {len(dirs)}"
            )
        norms = np.linalg.norm(dirs, axis=1)
        if np.any(norms <= 0.0):
            raise ValueError("ray_dirs_W must be non-zero vectors; got a zero row")
        target_code = _encode(self.keys(target[None]))

        # Clear the previous TARGET cube(s).
        old = (self._state == CubeState.TARGET) & (self._codes != target_code[0])
        self._remove(old)

        if len(origins):
            unit = dirs / norms[:, None]
            lengths = np.maximum(np.einsum("ij,ij->i", target - origins, unit), 0.0)
            step = 0.25 * self.cube_size
            n_steps = np.ceil(lengths / step).astype(np.int64) + 1
            total = int(n_steps.sum())
            ray_index = np.repeat(np.arange(len(origins)), n_steps)
            start = np.cumsum(n_steps) - n_steps
            local = np.arange(total) - np.repeat(start, n_steps)
            fraction = np.minimum(local * step, np.repeat(lengths, n_steps))
            samples = origins[ray_index] + fraction[:, None] * unit[ray_index]
            codes = np.unique(_encode(self.keys(samples)))
            codes = codes[codes != target_code[0]]
            self._set_codes(codes, CubeState.IGNORED, time_s)
        radius = self.params.target_clear_radius_m
        if radius > 0.0 and len(self._codes):
            near = np.linalg.norm(self.key_centers(_decode(self._codes)) - target, axis=1)
            surface = (near <= radius) & (
                (self._state == CubeState.OCCUPIED) | (self._state == CubeState.OBSTACLE)
            )
            if np.any(surface):
                self._set_codes(self._codes[surface], CubeState.IGNORED, time_s)
        self._set_codes(target_code, CubeState.TARGET, time_s)
        self._target_point = target.copy()
        self._touch()

    def target_point(self) -> np.ndarray | None:
        """The target position given to :meth:`set_target` while its TARGET cube exists, m.

        Finer than the TARGET cube's centre (up to half a cube diagonal, 8.7 cm at 10 cm, away):
        the vision force attracts to this point so the commanded 0.5 m stop is kept to a few
        centimetres. None when there is no TARGET cube or it was set by :meth:`set_state`.
        """
        if self._target_point is None or not np.any(self._state == CubeState.TARGET):
            return None
        return self._target_point

    def clear_target(self) -> None:
        """Remove the TARGET cube (if any)."""
        self._check_writable("clear_target")
        if self._remove(self._state == CubeState.TARGET):
            self._touch()

    def vanish(self, p_W_vehicle, time_s: float) -> int:
        """Drop cubes farther than ``vanish_distance_m`` or older than ``vanish_age_s``.

        Args:
            p_W_vehicle: (3,) current vehicle (or camera) position, m; distance is measured to
                each cube's centre.
            time_s: current time, s; age is ``time_s`` minus the cube's last update time.

        Returns:
            The number of cubes removed.
        """
        self._check_writable("vanish")
        p = as_vector(p_W_vehicle, "p_W_vehicle")
        check_finite("time_s", time_s)
        time_s = float(time_s)
        if len(self._codes) == 0:
            return 0
        remove = np.zeros(len(self._codes), bool)
        if math.isfinite(self.params.vanish_distance_m):
            centers = self.key_centers(_decode(self._codes))
            remove |= np.linalg.norm(centers - p, axis=1) > self.params.vanish_distance_m
        if math.isfinite(self.params.vanish_age_s):
            remove |= (time_s - self._time) > self.params.vanish_age_s
        removed = self._remove(remove)
        if removed:
            self._touch()
        return removed

    def clear(self) -> None:
        """Remove every cube."""
        self._check_writable("clear")
        if len(self._codes):
            self._remove(np.ones(len(self._codes), bool))
            self._touch()

    # ------------------------------------------------------------------ queries
    def _cached(self) -> dict:
        if self._cache_version != self.version:
            self._cache = {}
            self._cache_version = self.version
        return self._cache

    def centers(self, state: CubeState) -> np.ndarray:
        """(N, 3) float64 centres (m) of the cubes in ``state`` (FREE: empty), cached.

        The array is recomputed only after a change (``version`` moved): repeated calls on an
        unchanged map are O(1) and return the same (read-only) array object.
        """
        state = CubeState(state)
        cache = self._cached()
        if state not in cache:
            mask = self._state == state
            centers = self.key_centers(_decode(self._codes[mask]))
            centers.setflags(write=False)
            cache[state] = centers
        return cache[state]

    def counts(self) -> dict[CubeState, int]:
        """Number of cubes per state (FREE is always 0: free cubes are not stored)."""
        cache = self._cached()
        if "counts" not in cache:
            histogram = np.bincount(self._state.astype(np.int64), minlength=len(_STATES))
            cache["counts"] = {state: int(histogram[state]) for state in _STATES}
        return dict(cache["counts"])

    def keys_and_states(self) -> tuple[np.ndarray, np.ndarray]:
        """All stored cubes: keys (N, 3) int64 and states (N,) int8 (copies)."""
        return _decode(self._codes), self._state.copy()

    def states_at(self, points_W) -> np.ndarray:
        """States (N,) int8 of the cubes containing ``points_W`` (N, 3) m (FREE if absent)."""
        codes = _encode(self.keys(points_W))
        index, found = self._lookup(codes)
        states = np.zeros(len(codes), np.int8)
        states[found] = self._state[index[found]]
        return states

    def cube_records(self, points_W) -> dict[str, np.ndarray]:
        """Stored data of the cubes containing ``points_W`` (N, 3) m.

        Returns a dict of arrays with N rows: ``state`` (int8), ``count`` (int64),
        ``last_camera_W`` (N, 3) m (NaN if none), ``time_s`` (NaN if absent) and ``found``.
        """
        codes = _encode(self.keys(points_W))
        index, found = self._lookup(codes)
        n = len(codes)
        record = {
            "found": found,
            "state": np.zeros(n, np.int8),
            "count": np.zeros(n, np.int64),
            "last_camera_W": np.full((n, 3), np.nan),
            "time_s": np.full(n, np.nan),
        }
        record["state"][found] = self._state[index[found]]
        record["count"][found] = self._count[index[found]]
        record["last_camera_W"][found] = self._last_camera[index[found]]
        record["time_s"][found] = self._time[index[found]]
        return record


def read_saved_map(path, label: str = "final"):
    """The ``label`` map (``final`` or ``inspection``) of a run folder's ``map.npz`` as
    ``(keys, states, cube_size_m)``: (N, 3) integer cube keys, their (N,) :class:`CubeState`
    values and the cube's edge, m; None when the file or that map is not there (a run without
    the camera's map)."""
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        return None
    with np.load(path) as saved:
        if f"{label}_keys" not in saved.files:
            return None
        return saved[f"{label}_keys"], saved[f"{label}_states"], float(saved["cube_size_m"])


def load_saved_map(path, label: str = "final") -> OccupancyMap | None:
    """The ``label`` map of a run folder's ``map.npz`` (:func:`read_saved_map`) as an
    :class:`OccupancyMap`; None when the file or that map is not there."""
    saved = read_saved_map(path, label)
    if saved is None:
        return None
    keys, states, cube = saved
    occupancy = OccupancyMap(cube_size=cube)
    for state in np.unique(states):
        occupancy.set_state(occupancy.key_centers(keys[states == state]), CubeState(state))
    return occupancy
