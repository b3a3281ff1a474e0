"""Predicted snap visibility: what the env's snap maps would show in a state the expert has not reached."""

from __future__ import annotations

import numpy as np

from common.render.camera import Camera
from common.render.snapmap import SNAP_RADIUS, snap_maps
from common.scene.scene import Scene


class SnapCloud:
    """The scene's snaps as flat arrays, to predict what the snap maps of a state not reached yet show.

    A prediction runs the env's own rasteriser (`common.render.snapmap.snap_maps`, free snaps over
    mated ones) on the queried snaps and on every snap whose disc can reach theirs, so at the queried
    pixels it agrees with the map the env would draw. Brick bodies are ignored, as in the env's default
    (in its occluded mode a prediction is optimistic).
    """

    def __init__(self, scene: Scene, camera: Camera, frame: np.ndarray | None = None) -> None:
        """Index a scene's snaps; with frame (4x4), as they would lie after moving the scene by it."""
        self.scene = scene
        self.camera = camera
        instance, snap, positions, polarity, partner = [], [], [], [], []
        for inst in scene.instances():
            world, _ = scene.connections.world_snaps(inst.id)
            count = len(world)
            mates = np.zeros(count, dtype=np.int64)
            for own, (other, _) in scene.connections.edges_of(inst.id).items():
                mates[own] = other
            instance.append(np.full(count, inst.id, dtype=np.int64))
            snap.append(np.arange(count, dtype=np.int64))
            positions.append(world)
            polarity.append(np.asarray(inst.shape.snap_polarities, dtype=np.int64))
            partner.append(mates)
        self.instance = np.concatenate(instance) if instance else np.zeros(0, np.int64)
        self.snap = np.concatenate(snap) if snap else np.zeros(0, np.int64)
        self.positions = np.concatenate(positions) if positions else np.zeros((0, 3))
        self.polarity = np.concatenate(polarity) if polarity else np.zeros(0, np.int64)
        self.partner = np.concatenate(partner) if partner else np.zeros(0, np.int64)
        self.labels = np.stack([self.instance, self.snap], axis=1)
        if frame is not None:
            self.positions = self.positions @ frame[:3, :3].T + frame[:3, 3]
        self.rows_cols, self.depth = camera.project(self.positions)
        self.radius_px = SNAP_RADIUS * camera.focal_px / np.maximum(self.depth, camera.near)
        self._row = {(int(i), int(k)): r for r, (i, k) in enumerate(self.labels.tolist())}

    def visible(
        self,
        queries: list[tuple[int, int]],
        gone: int,
        pose: np.ndarray | None = None,
        mated: tuple[tuple[int, int], ...] = (),
    ) -> list[bool]:
        """Whether each queried snap would be drawn once brick `gone` is removed (or moved to `pose`).

        Args:
            queries: (instance, snap) labels; those of `gone` mean its snaps at `pose`.
            gone: the brick taken out (or moved); its connections come undone.
            pose: where `gone` stands now, its snaps all free; None when it is removed.
            mated: (instance, snap) labels mated in that state besides the scene's own connections
                (the moved brick's snap and the one it would be attached to).
        """
        keep = self.instance != gone
        positions, polarity, labels = self.positions[keep], self.polarity[keep], self.labels[keep]
        rows_cols, radius = self.rows_cols[keep], self.radius_px[keep]
        is_mated = (self.partner[keep] > 0) & (self.partner[keep] != gone)
        new_row = np.cumsum(keep) - 1
        if pose is not None:
            shape = self.scene[gone].shape
            moved = shape.snap_positions @ pose[:3, :3].T + pose[:3, 3]
            moved_rc, moved_depth = self.camera.project(moved)
            positions = np.concatenate([positions, moved])
            polarity = np.concatenate([polarity, np.asarray(shape.snap_polarities, dtype=np.int64)])
            count = len(moved)
            labels = np.concatenate([labels, np.stack([np.full(count, gone), np.arange(count)], axis=1)])
            rows_cols = np.concatenate([rows_cols, moved_rc])
            radius = np.concatenate(
                [radius, SNAP_RADIUS * self.camera.focal_px / np.maximum(moved_depth, self.camera.near)]
            )
            is_mated = np.concatenate([is_mated, np.zeros(count, dtype=bool)])
        base = int(keep.sum())
        for i, k in mated:
            is_mated[base + k if i == gone else int(new_row[self._row[(i, k)]])] = True
        index = np.array(
            [base + k if i == gone else int(new_row[self._row[(i, k)]]) for i, k in queries], dtype=np.int64
        )
        # Only snaps whose discs (plus the always-drawn centre pixel) can share a pixel with a query matter.
        gap = np.linalg.norm(rows_cols[:, None, :] - rows_cols[None, index, :], axis=2)
        near = (gap <= radius[:, None] + radius[None, index] + 2.0).any(axis=1)
        near[index] = True
        subset = np.flatnonzero(near)
        pos_map, neg_map = snap_maps(
            self.camera,
            positions[subset],
            polarity[subset],
            labels[subset],
            mated=is_mated[subset],
        )
        out = []
        for (i, k), row in zip(queries, index.tolist(), strict=True):
            shown = pos_map if polarity[row] > 0 else neg_map
            out.append(bool(((shown[..., 0] == i) & (shown[..., 1] == k)).any()))
        return out


def disc_pixels(
    camera: Camera, rows_cols: np.ndarray, depth: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pixels each snap proxy covers, by the rule of `common.render.snapmap` (tests check they agree).

    Every pixel whose centre lies within the proxy's disc, plus always the pixel nearest its centre;
    snaps outside the view volume cover nothing. Returns (flat pixel index, front depth of the proxy
    sphere at that pixel, snap index), sorted by snap.
    """
    height, width = camera.height, camera.width
    shown = np.flatnonzero((depth > camera.near) & (depth < camera.far))
    radius_px = np.zeros(len(depth))
    radius_px[shown] = SNAP_RADIUS * camera.focal_px / depth[shown]
    margin = radius_px + 1.0
    rows, cols = rows_cols[:, 0], rows_cols[:, 1]
    inside_view = (
        (rows > -margin) & (rows < height - 1 + margin) & (cols > -margin) & (cols < width - 1 + margin)
    )
    shown = shown[inside_view[shown]]
    window = np.floor(radius_px[shown] + 0.5).astype(np.int64)
    parts = []
    for k in np.unique(window).tolist():  # one window size per group bounds memory for close-ups
        group = shown[window == k]
        offsets = np.arange(-k, k + 1)
        d_row, d_col = (a.ravel() for a in np.meshgrid(offsets, offsets, indexing="ij"))
        centre_row, centre_col = np.rint(rows[group]), np.rint(cols[group])
        off_row = (centre_row - rows[group])[:, None] + d_row[None, :]
        off_col = (centre_col - cols[group])[:, None] + d_col[None, :]
        dist2 = off_row * off_row + off_col * off_col
        inside = dist2 <= (radius_px[group] ** 2)[:, None]
        inside[:, len(d_row) // 2] = True  # the pixel nearest the centre is always drawn
        member, slot = np.nonzero(inside)
        pixel_row = centre_row.astype(np.int64)[member] + d_row[slot]
        pixel_col = centre_col.astype(np.int64)[member] + d_col[slot]
        ok = (pixel_row >= 0) & (pixel_row < height) & (pixel_col >= 0) & (pixel_col < width)
        member, slot, pixel_row, pixel_col = member[ok], slot[ok], pixel_row[ok], pixel_col[ok]
        z = depth[group][member]
        lateral2 = dist2[member, slot] * (z / camera.focal_px) ** 2
        front = z - np.sqrt(np.clip(SNAP_RADIUS * SNAP_RADIUS - lateral2, 0.0, None))
        parts.append((pixel_row * width + pixel_col, front, group[member]))
    if not parts:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64)
    pix, front, snap = (np.concatenate(arrays) for arrays in zip(*parts, strict=True))
    order = np.argsort(snap, kind="stable")
    return pix[order], front[order], snap[order]


def place_visibility(cloud: SnapCloud) -> dict[int, bool]:
    """For every attached brick b: would one of the snaps it is attached to show once b is removed?

    These are the place snaps of b's rebuild, which happens in the state without b. One vectorised
    pass over every connection of the scene: a place snap q (free once b is gone) shows at a pixel of
    its disc where no other snap of its polarity, not of b, is nearer and free (the env draws free
    snaps over mated ones; snaps mated to b come free too). Depth ties count as hidden.
    """
    pix, front, owner = disc_pixels(cloud.camera, cloud.rows_cols, cloud.depth)
    height, width = cloud.camera.height, cloud.camera.width
    slot = (cloud.polarity[owner] < 0).astype(np.int64) * (height * width) + pix
    quantised = np.floor(front * 64.0).astype(np.int64)
    order = np.argsort(slot, kind="stable")
    groups, group_start, group_size = np.unique(slot[order], return_index=True, return_counts=True)
    # One query per connection: the place snap q (a row of the cloud) and the brick b that leaves.
    rows_q = np.flatnonzero(cloud.partner > 0)
    leaving = cloud.partner[rows_q]
    entries_per_snap = np.bincount(owner, minlength=len(cloud.instance))
    first_entry = np.concatenate([[0], np.cumsum(entries_per_snap)[:-1]])
    count_q = entries_per_snap[rows_q]
    query_of_entry = np.repeat(np.arange(len(rows_q)), count_q)
    entry = np.repeat(first_entry[rows_q], count_q) + _ramp(count_q)  # q's pixels
    group = np.searchsorted(groups, slot[entry])
    size = group_size[group]
    pair_entry = np.repeat(np.arange(len(entry)), size)
    rival = order[np.repeat(group_start[group], size) + _ramp(size)]  # every snap drawn at those pixels
    rival_snap = owner[rival]
    b = leaving[query_of_entry][pair_entry]
    counts = (cloud.instance[rival_snap] != b) & (rival_snap != rows_q[query_of_entry][pair_entry])
    nearer = quantised[rival] <= quantised[entry][pair_entry]
    free = (cloud.partner[rival_snap] == 0) | (cloud.partner[rival_snap] == b)
    beaten = np.bincount(pair_entry, weights=counts & nearer & free, minlength=len(entry)) > 0
    shown = np.bincount(query_of_entry, weights=~beaten, minlength=len(rows_q)) > 0
    out: dict[int, bool] = {}
    for brick, ok in zip(leaving.tolist(), shown.tolist(), strict=True):
        out[brick] = out.get(brick, False) or ok
    return out


def _ramp(counts: np.ndarray) -> np.ndarray:
    """0..n-1 for each n in counts, concatenated."""
    total = int(counts.sum())
    return np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
