"""Snap maps by a vectorised numpy rasteriser: per pixel the (instance id, snap id) of the snap drawn there.

Each snap is drawn as a small proxy: a sphere of radius `SNAP_RADIUS` (LTRON's snap radius, 6 LDU)
centred on the snap frame origin. Its image is a disc of radius ``6 * focal_px / depth`` pixels (about
1.5 px at 128 px and 450 LDU, so a stud is roughly 3 px wide), and every pixel whose centre falls inside
the disc, plus always the pixel nearest the projected centre, is a candidate with the depth of the
sphere's front surface there. Among the snaps of one polarity the nearest candidate wins (a z-buffer),
so each pixel holds exactly one (instance, snap) or the background (0, 0); there is no blending.

By default brick bodies do not hide snaps (LTRON's default: its mask passes draw only the snap meshes).
With a body depth map (the colour pass's depth buffer, linear LDU, 0 = background) a candidate is kept
only where it lies no more than `OCCLUSION_TOLERANCE` LDU behind the body surface, which hides, for
example, the anti-studs under a brick seen from above. The tolerance covers the snap's own stud, whose
wall can be up to about 1.2 LDU nearer than the sphere's front at LTRON's 30 degree elevation.

Why numpy rather than GL id passes: see docs/render.md (measured: a few tenths of a millisecond for
both maps at 40 bricks, against about 2-3 ms per extra GL pass, and no MSAA to defeat).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from common.render.camera import Camera
from common.scene.scene import Scene

SNAP_RADIUS = 6.0
"""LDU radius of the snap proxy sphere (LTRON's snap cylinder radius)."""
OCCLUSION_TOLERANCE = 2.0
"""LDU a snap proxy may lie behind the body surface and still count as visible (occluded mode)."""
_MAX_CANDIDATES = 1 << 20
"""Candidate pixels per chunk: bounds memory when the camera is close and proxies are large."""
_DEPTH_STEPS_PER_LDU = 64.0
"""z-buffer depth resolution (1/64 LDU) in the packed sort key."""


def mated_snaps(scene: Scene, labels: np.ndarray) -> np.ndarray:
    """(S,) bool: which (instance id, snap id) labels are connected in the scene."""
    edges = scene.edges()
    if not edges:
        return np.zeros(len(labels), dtype=bool)
    pairs = np.array(edges, dtype=np.int64)
    mated_keys = pairs[:, 0] * 65536 + pairs[:, 2]
    return np.isin(labels[:, 0].astype(np.int64) * 65536 + labels[:, 1], mated_keys)


def snap_maps(
    camera: Camera,
    positions: np.ndarray,
    polarities: np.ndarray,
    labels: np.ndarray,
    body_depth: np.ndarray | None = None,
    radius: float = SNAP_RADIUS,
    tolerance: float = OCCLUSION_TOLERANCE,
    mated: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Both snap maps, stud (+) and anti-stud (-), in one vectorised pass.

    Args:
        camera: the view; each map is camera.height x camera.width.
        positions: (S, 3) world snap positions, LDU.
        polarities: (S,) +1 for studs, -1 for anti-studs.
        labels: (S, 2) int (instance id, snap id) written where each snap wins.
        body_depth: (H, W) linear depth of the brick bodies (0 = background) to occlude snaps by,
            or None to draw every snap regardless of bodies.
        radius: proxy sphere radius, LDU.
        tolerance: occluded mode: LDU a proxy may lie behind the body surface and still show.
        mated: (S,) bool, snaps already connected. Free snaps are drawn over mated ones (each group
            z-buffered in itself): only a free snap can take a new connection, so a free one behind
            a mated one (a wheel pin under a covered chassis stud) must still be clickable.

    Returns:
        (pos_map, neg_map), each (H, W, 2) int32, (0, 0) where no snap of that polarity is drawn.
    """
    layers = (np.asarray(polarities).reshape(-1) < 0).astype(np.int64)
    priority = None if mated is None else np.asarray(mated, dtype=np.int64).reshape(-1)
    maps = _rasterise(camera, positions, labels, layers, 2, body_depth, radius, tolerance, priority)
    return maps[0], maps[1]


def rasterise_snaps(
    camera: Camera,
    positions: np.ndarray,
    labels: np.ndarray,
    body_depth: np.ndarray | None = None,
    radius: float = SNAP_RADIUS,
    tolerance: float = OCCLUSION_TOLERANCE,
) -> np.ndarray:
    """One (H, W, 2) int32 snap map of the given snaps, whatever their polarity (see `snap_maps`)."""
    layers = np.zeros(len(np.asarray(positions).reshape(-1, 3)), dtype=np.int64)
    return _rasterise(camera, positions, labels, layers, 1, body_depth, radius, tolerance)[0]


def _rasterise(
    camera: Camera,
    positions: np.ndarray,
    labels: np.ndarray,
    layers: np.ndarray,
    n_layers: int,
    body_depth: np.ndarray | None,
    radius: float,
    tolerance: float,
    priority: np.ndarray | None = None,
) -> np.ndarray:
    """(n_layers, H, W, 2) maps; snap i is drawn into map layers[i] (z-buffered within each map).

    With a priority (S,) of 0 or 1, every priority-0 candidate of a pixel beats every priority-1 one.
    """
    height, width = camera.height, camera.width
    out = np.zeros((n_layers * height * width, 2), dtype=np.int32)
    shaped = out.reshape(n_layers, height, width, 2)
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(positions) == 0:
        return shaped
    rows_cols, depth = camera.project(positions)
    visible = (depth > camera.near) & (depth < camera.far)
    # Proxies whose disc cannot reach the image are dropped before any per-pixel work.
    radius_px = radius * camera.focal_px / np.where(visible, depth, 1.0)
    margin = radius_px + 1.0
    visible &= (rows_cols[:, 0] > -margin) & (rows_cols[:, 0] < height - 1 + margin)
    visible &= (rows_cols[:, 1] > -margin) & (rows_cols[:, 1] < width - 1 + margin)
    index = np.flatnonzero(visible)
    if len(index) == 0:
        return shaped

    k = _half_window(float(radius_px[index].max()))
    if len(index) * (2 * k + 1) ** 2 <= _MAX_CANDIDATES:
        pix, dep, own = _candidates(camera, rows_cols[index], depth[index], radius_px[index], radius)
        own = index[own]
    else:  # close-up camera, large discs: bound memory by grouping snaps of similar pixel radius
        parts = []
        for chunk in _chunks(index, radius_px):
            c_pix, c_dep, c_own = _candidates(
                camera, rows_cols[chunk], depth[chunk], radius_px[chunk], radius
            )
            parts.append((c_pix, c_dep, chunk[c_own]))
        pix, dep, own = (np.concatenate(arrays) for arrays in zip(*parts, strict=True))
    if body_depth is not None:
        body = np.asarray(body_depth, dtype=np.float64).reshape(-1)[pix]
        keep = (body <= 0.0) | (dep <= body + tolerance)
        pix, dep, own = pix[keep], dep[keep], own[keep]
    if len(pix) == 0:
        return shaped
    # z-buffer: one sort by (map, pixel, priority, depth) packed into an int64 key; the first wins.
    slot = layers[own] * (height * width) + pix
    quantised = np.clip(dep * _DEPTH_STEPS_PER_LDU, 0, (1 << 32) - 1).astype(np.int64)
    rank = np.zeros_like(own) if priority is None else priority[own]
    order = np.argsort((slot << 33) | (rank << 32) | quantised)
    slot_sorted = slot[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = slot_sorted[1:] != slot_sorted[:-1]
    winners = order[first]
    out[slot[winners]] = np.asarray(labels, dtype=np.int32).reshape(-1, 2)[own[winners]]
    return shaped


def _chunks(index: np.ndarray, radius_px: np.ndarray) -> list[np.ndarray]:
    """Split snaps into groups of similar pixel radius, each small enough for one vectorised pass."""
    window = np.floor(radius_px[index] + 0.5).astype(np.int64)
    out: list[np.ndarray] = []
    for k in np.unique(window):
        members = index[window == k]
        per_chunk = max(1, _MAX_CANDIDATES // int((2 * k + 1) ** 2))
        out.extend(members[i : i + per_chunk] for i in range(0, len(members), per_chunk))
    return out


def _half_window(radius_px: float) -> int:
    """Half-size of the pixel window that holds every pixel centre within radius_px of a point.

    The point is at most 0.5 px from its nearest pixel centre (the window's centre) along each axis.
    """
    return max(0, math.floor(radius_px + 0.5))


@functools.lru_cache(maxsize=64)
def _window(k: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Row and column offsets of a (2k+1)^2 pixel window, and the index of its centre."""
    offsets = np.arange(-k, k + 1)
    d_row, d_col = (a.ravel() for a in np.meshgrid(offsets, offsets, indexing="ij"))
    return d_row, d_col, len(d_row) // 2


def _candidates(
    camera: Camera, rows_cols: np.ndarray, depth: np.ndarray, radius_px: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels covered by each proxy disc: (flat pixel index, proxy front depth, local snap index)."""
    height, width = camera.height, camera.width
    d_row, d_col, centre = _window(_half_window(float(radius_px.max())))
    centre_row = np.rint(rows_cols[:, 0])
    centre_col = np.rint(rows_cols[:, 1])
    off_row = (centre_row - rows_cols[:, 0])[:, None] + d_row[None, :]
    off_col = (centre_col - rows_cols[:, 1])[:, None] + d_col[None, :]
    dist2 = off_row * off_row + off_col * off_col
    inside = dist2 <= (radius_px * radius_px)[:, None]
    inside[:, centre] = True  # a far, tiny proxy still marks its pixel
    snap, slot = np.nonzero(inside)
    rows = centre_row.astype(np.int64)[snap] + d_row[slot]
    cols = centre_col.astype(np.int64)[snap] + d_col[slot]
    ok = (rows >= 0) & (rows < height) & (cols >= 0) & (cols < width)
    snap, slot, rows, cols = snap[ok], slot[ok], rows[ok], cols[ok]
    # Front surface of the sphere along each pixel's ray (pixel offsets scaled back to LDU).
    z = depth[snap]
    lateral2 = dist2[snap, slot] * (z / camera.focal_px) ** 2
    front = z - np.sqrt(np.clip(radius * radius - lateral2, 0.0, None))
    return rows * width + cols, front, snap
