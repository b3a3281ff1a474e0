"""Make-phase placement when no place snap can be clicked: proxy attachment, lifts and translate plans."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from common.env.cursor import click_button
from common.env.spaces import NUM_TRANSLATIONS, Mode, translation
from common.expert.labels import BACKGROUND, LabelBuilder, Option, SnapMaps, orientation_ok
from common.expert.lattice import fewest_moves, lattice_units, useful_translations
from common.expert.state import ExpertLabel, ExpertState
from common.expert.visibility import SnapCloud
from common.metrics.statistics import MatchStatistics
from common.scene import edits
from common.scene.scene import WORLD_LIMIT, world_bounds

PLAN_SLACK = 2
"""Translate plans may be this many moves longer than the fewest moves ignoring collisions and visibility."""


class PlacementPlanner:
    """Moves a misplaced brick of one state into place by translations, with proxies and lifts.

    It reads the state's snap maps and turns its choices into labels with the given builder; it caches
    the snap cloud and the slide checks of that state.
    """

    def __init__(self, state: ExpertState, maps: SnapMaps, labels: LabelBuilder) -> None:
        self.scene = state.scene
        self.axis_frame = state.axis_frame
        self.camera = state.camera
        self.maps = maps
        self.labels = labels
        self._snap_cloud: SnapCloud | None = None
        self._slide_cache: dict[tuple[int, tuple[float, ...], tuple[float, ...]], bool] = {}

    def lattice_moves(self, pose: np.ndarray, desired: np.ndarray) -> int | None:
        """Fewest translations from pose to the desired position (no obstacles), None off the lattice."""
        return fewest_moves(self.axis_frame.T @ (desired[:3, 3] - pose[:3, 3]))

    def cloud(self) -> SnapCloud | None:
        """The state's snap cloud, for predicting snap maps of moved bricks; None without a camera."""
        if self.camera is None:
            return None
        if self._snap_cloud is None:
            self._snap_cloud = SnapCloud(self.scene, self.camera)
        return self._snap_cloud

    def lift_options(self, brick: int) -> list[Option]:
        """Assemble options releasing on the background: the brick floats above the scene, x and z kept."""
        shape = self.scene[brick].shape
        options = []
        for snap in shape.snaps:
            if self.maps.visible(brick, snap.index):
                if edits.pick_and_place(self.scene, (brick, snap.index), None, commit=False).ok:
                    options.append(
                        Option(Mode.ASSEMBLE, click_button(snap.polarity), (brick, snap.index), BACKGROUND)
                    )
        return options

    def proxy(
        self,
        brick: int,
        desired: np.ndarray,
        stats: MatchStatistics,
        places: set[tuple[int, int]],
    ) -> ExpertLabel | None:
        """Attach the brick to a visible free snap of a correctly placed brick that puts it on the lattice.

        Among the attachments whose pose lies on the translate lattice of the target, those already in
        the target orientation come first, then those with the fewest translations left.
        """
        inst = self.scene[brick]
        shape = inst.shape
        picks = [snap for snap in shape.snaps if self.maps.visible(brick, snap.index)]
        wanted = {(snap.kind, -int(snap.polarity)) for snap in picks}
        free: dict[tuple[str, int], list[tuple[int, int]]] = defaultdict(list)
        for other in stats.true_positives:
            taken = self.scene.connections.edges_of(other)
            for snap in self.scene[other].shape.snaps:
                key = (snap.kind, int(snap.polarity))
                if (
                    key in wanted
                    and snap.index not in taken
                    and (other, snap.index) not in places
                    and self.maps.visible(other, snap.index)
                ):
                    free[key].append((other, snap.index))
        ranked: dict[tuple[int, int], list[Option]] = defaultdict(list)
        for pick in picks:
            for other, place in free[(pick.kind, -int(pick.polarity))]:
                frame = self.scene[other].pose @ self.scene[other].shape.snaps[place].frame
                rolls = edits.mating_poses(shape, pick.index, frame, inst.pose)
                if all(self.lattice_moves(pose, desired) is None for pose in rolls):
                    continue
                result = edits.pick_and_place(self.scene, (brick, pick.index), (other, place), commit=False)
                if not result.ok or result.pose is None:
                    continue
                moves = self.lattice_moves(result.pose, desired)
                if moves is None:
                    continue
                turned = 0 if orientation_ok(shape.class_id, result.pose, desired) else 1
                if turned and not self._liftable(brick, result.pose, (brick, pick.index), (other, place)):
                    continue  # it could neither be turned there nor lifted off to be turned
                ranked[(turned, moves)].append(
                    Option(Mode.ASSEMBLE, click_button(pick.polarity), (brick, pick.index), (other, place))
                )
        if not ranked:
            return None
        return self.labels.cursor(
            ranked[min(ranked)], "attach the brick where it can be translated into place"
        )

    def _liftable(self, brick: int, pose: np.ndarray, *mated: tuple[int, int]) -> bool:
        """Whether the brick, attached at pose by the `mated` snaps, would show a snap free to slide off."""
        cloud = self.cloud()
        shape = self.scene[brick].shape
        queries = [(brick, snap.index) for snap in shape.snaps]
        shown = (
            cloud.visible(queries, brick, pose, mated=mated) if cloud is not None else [True] * len(queries)
        )
        return any(
            ok and self.slides_free(brick, pose, snap.index)
            for snap, ok in zip(shape.snaps, shown, strict=True)
        )

    def planned_translation(self, brick: int, desired: np.ndarray) -> ExpertLabel | None:
        """First moves of the shortest feasible translate sequences to the target position.

        Every step must be a legal translate: a visible snap of the brick to click (predicted with the
        snap-map rasteriser for the states after the first), free to slide off along that snap before
        and after the move. Plans up to PLAN_SLACK moves longer than the obstacle-free minimum are tried.
        """
        inst = self.scene[brick]
        frame = self.axis_frame
        delta = frame.T @ (desired[:3, 3] - inst.pose[:3, 3])
        need = fewest_moves(delta)
        if not need:
            return None
        visible = [snap.index for snap in inst.shape.snaps if self.maps.visible(brick, snap.index)]
        memo: dict[tuple[tuple[int, ...], int], bool] = {}
        first: dict[int, list[int]] = {}  # translation index -> snaps a click on which moves the brick
        for length in range(need, need + PLAN_SLACK + 1):
            options: list[Option] = []
            for index, axis, distance, rest in useful_translations(delta, length):
                if index not in first:
                    first[index] = [
                        snap
                        for snap in visible
                        if edits.translate(self.scene, brick, snap, axis, distance, frame, commit=False).ok
                    ]
                if first[index] and self._reachable(brick, desired, rest, length - 1, memo):
                    options.extend(
                        Option(
                            Mode.TRANSLATE,
                            click_button(inst.shape.snaps[snap].polarity),
                            (brick, snap),
                            param=index,
                        )
                        for snap in first[index]
                    )
            if options:
                return self.labels.cursor(
                    options, "move the brick along a translate plan to its target position"
                )
        return None

    def _reachable(
        self,
        brick: int,
        desired: np.ndarray,
        rest: np.ndarray,
        depth: int,
        memo: dict[tuple[tuple[int, ...], int], bool],
    ) -> bool:
        """Whether `depth` legal translations take the brick from desired - rest to the target position."""
        units = lattice_units(rest)
        assert units is not None
        key = (tuple(units.tolist()), depth)
        if key in memo:
            return memo[key]
        memo[key] = False
        if depth == 0:
            memo[key] = not units.any()
            return memo[key]
        frame = self.axis_frame
        inst = self.scene[brick]
        pose = inst.pose.copy()
        pose[:3, 3] = desired[:3, 3] - frame @ rest
        clickable = self._clickable_at(brick, pose)
        if not clickable:
            return False
        for _, axis, distance, after in useful_translations(rest, depth):
            moved = pose.copy()
            moved[:3, 3] += frame[:, axis] * distance
            if np.abs(world_bounds(inst.shape, moved)).max() > WORLD_LIMIT:
                continue
            if any(self.slides_free(brick, moved, snap) for snap in clickable) and self._reachable(
                brick, desired, after, depth - 1, memo
            ):
                memo[key] = True
                return True
        return False

    def _clickable_at(self, brick: int, pose: np.ndarray) -> list[int]:
        """Snaps of the brick, moved to pose, that would be drawn and are free to slide off there."""
        shape = self.scene[brick].shape
        cloud = self.cloud()
        queries = [(brick, snap.index) for snap in shape.snaps]
        shown = cloud.visible(queries, brick, pose) if cloud is not None else [True] * len(queries)
        return [
            snap.index
            for snap, ok in zip(shape.snaps, shown, strict=True)
            if ok and self.slides_free(brick, pose, snap.index)
        ]

    def slides_free(self, brick: int, pose: np.ndarray, snap: int) -> bool:
        """Whether the brick, at pose, could slide off along the snap without hitting another brick."""
        shape = self.scene[brick].shape
        direction = pose[:3, :3] @ shape.snap_axes[snap] * float(shape.snap_polarities[snap])
        key = (brick, tuple(np.round(pose[:3, 3], 3).tolist()), tuple(np.round(direction, 6).tolist()))
        if key not in self._slide_cache:
            hit = self.scene.collision.slide_hit(shape, pose, snap, ignore=brick)
            self._slide_cache[key] = hit is None
        return self._slide_cache[key]

    def translate(self, brick: int, desired: np.ndarray) -> ExpertLabel:
        """Translations that bring the brick closest to its target position (Manhattan distance)."""
        inst = self.scene[brick]
        frame = self.axis_frame
        now = float(np.abs(desired[:3, 3] - inst.pose[:3, 3]).sum())
        by_distance: dict[float, list[int]] = defaultdict(list)
        for index in range(NUM_TRANSLATIONS):
            axis, distance = translation(index)
            moved = inst.pose[:3, 3] + frame[:, axis] * distance
            left = round(float(np.abs(desired[:3, 3] - moved).sum()), 6)
            if left < now - 1e-6:
                by_distance[left].append(index)
        visible = [s for s in inst.shape.snaps if self.maps.visible(brick, s.index)]
        for left in sorted(by_distance):
            options = []
            for index in by_distance[left]:
                axis, distance = translation(index)
                for snap in visible:
                    result = edits.translate(
                        self.scene, brick, snap.index, axis, distance, frame, commit=False
                    )
                    if result.ok:
                        options.append(
                            Option(
                                Mode.TRANSLATE, click_button(snap.polarity), (brick, snap.index), param=index
                            )
                        )
            if options:
                return self.labels.cursor(options, "move the brick toward its target position")
        return self.labels.terminate(f"brick {brick} cannot be moved toward its target pose")
