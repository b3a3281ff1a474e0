"""The expert's decision procedure: paper Algorithm 1 with LTRON's details (ltron-facts section 5)."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.bricks.rotations import ORTHOGONAL_ROTATIONS, inverse_rigid, rotation_index
from common.bricks.shape import BrickShape
from common.env.cursor import SnapPixels, click_button
from common.env.spaces import NUM_TRANSLATIONS, Mode, Phase, translation
from common.expert.state import ExpertLabel, ExpertState
from common.metrics.matching import poses_match
from common.metrics.statistics import MatchStatistics, match_statistics
from common.scene import edits
from common.scene.assembly import Assembly
from common.scene.scene import Scene


@dataclass(frozen=True)
class _Option:
    """One equally good cursor action: mode, button, click snap, release snap, parameter."""

    mode: Mode
    button: int
    click: tuple[int, int]
    release: tuple[int, int] | None = None
    param: int = 0


class _Maps:
    """Lazily indexed snap maps, by polarity (+1 studs, -1 anti-studs)."""

    def __init__(self, state: ExpertState) -> None:
        self._raw = {1: state.pos_snaps, -1: state.neg_snaps}
        self._index: dict[int, SnapPixels] = {}

    def __getitem__(self, polarity: int) -> SnapPixels:
        if polarity not in self._index:
            self._index[polarity] = SnapPixels(self._raw[polarity])
        return self._index[polarity]

    @property
    def shape(self) -> tuple[int, int]:
        h, w = self._raw[1].shape[:2]
        return h, w


def _blank_action(height: int, width: int) -> dict[str, Any]:
    return {
        "mode": 0, "rotation": 0, "translation": 0, "shape": 0, "color": 0, "button": 1,
        "click": np.zeros(2, np.int64), "release": np.zeros(2, np.int64),
    }  # fmt: skip


class Expert:
    """Labels states with the best next action (a random one among equally good ones) and masks.

    Example:
        expert = Expert()
        label = expert.label(ExpertState.from_env(env), rng)
        if label.valid:
            env.step(label.action)
    """

    def label(self, state: ExpertState, rng: np.random.Generator) -> ExpertLabel:
        """The expert's label for a state; never raises for a reachable state."""
        return _Labeller(state, rng).run()


class _Labeller:
    """One labelling pass (holds the per-state caches)."""

    def __init__(self, state: ExpertState, rng: np.random.Generator) -> None:
        self.s = state
        self.rng = rng
        self.maps = _Maps(state)
        self.scene: Scene = state.scene

    # -- results ---------------------------------------------------------------------------------

    def _empty_mask(self) -> np.ndarray:
        return np.zeros(self.maps.shape, dtype=bool)

    def terminate(self, reason: str) -> ExpertLabel:
        h, w = self.maps.shape
        return ExpertLabel(
            False, "terminate", _blank_action(h, w), self._empty_mask(), self._empty_mask(), reason
        )

    def simple(self, mode: Mode, reason: str = "", **fields: Any) -> ExpertLabel:
        h, w = self.maps.shape
        action = _blank_action(h, w)
        action.update(mode=int(mode), **fields)
        return ExpertLabel(True, mode.name.lower(), action, self._empty_mask(), self._empty_mask(), reason)

    def cursor(self, options: list[_Option], reason: str) -> ExpertLabel:
        primary = options[int(self.rng.integers(len(options)))]
        same = [
            o for o in options if (o.mode, o.button, o.param) == (primary.mode, primary.button, primary.param)
        ]
        click_polarity = 1 if primary.button == 1 else -1
        click_mask = self.maps[click_polarity].mask(sorted({o.click for o in same}))
        release_mask = self._empty_mask()
        releases = sorted({o.release for o in same if o.click == primary.click and o.release is not None})
        if releases:
            release_mask = self.maps[-click_polarity].mask(releases)
        click_pixels = self.maps[click_polarity].pixels(*primary.click)
        h, w = self.maps.shape
        action = _blank_action(h, w)
        action.update(mode=int(primary.mode), button=primary.button)
        action["click"] = click_pixels[int(self.rng.integers(len(click_pixels)))].astype(np.int64)
        if primary.release is not None:
            release_pixels = self.maps[-click_polarity].pixels(*primary.release)
            action["release"] = release_pixels[int(self.rng.integers(len(release_pixels)))].astype(np.int64)
        if primary.mode == Mode.ROTATE:
            action["rotation"] = primary.param
        elif primary.mode == Mode.TRANSLATE:
            action["translation"] = primary.param
        return ExpertLabel(True, primary.mode.name.lower(), action, click_mask, release_mask, reason)

    # -- the procedure ---------------------------------------------------------------------------

    def run(self) -> ExpertLabel:
        current = self.scene.assembly()
        if self.s.phase == Phase.BREAK:
            return self.break_phase(current)
        return self.make_phase(current)

    def break_phase(self, current: Assembly) -> ExpertLabel:
        if not self.s.stack:
            return self.terminate("break phase with an empty instruction stack")
        reference = self.s.stack[-1]
        stats = match_statistics(current, reference)
        bad = _beyond_recovery(stats, current, reference)
        if bad:
            return self.terminate(bad)
        removed = len(reference) - len(current)
        if removed > 1 or removed < 0:
            return self.terminate(f"{removed} bricks changed since the last instruction")
        if len(current) == 0:
            return self.simple(Mode.PHASE, "everything is taken apart")
        if removed == 1:
            return self.simple(Mode.PUSH, "record the brick just removed")
        # Wrong bricks (a learner's insertions or moves) go first; then top-down, the oldest brick last.
        wrong = set(stats.false_positives) | set(stats.connected) | set(stats.disconnected)
        return self.remove(sorted(wrong) if wrong else None, "take the next brick off")

    def make_phase(self, current: Assembly) -> ExpertLabel:
        goal = self._recolored(self.s.stack[-1]) if self.s.stack else self.s.target
        stats = match_statistics(current, goal)
        if stats.perfect:
            if self.s.stack:
                return self.simple(Mode.POP, "the scene matches the top instruction")
            return self.simple(Mode.DONE, "the scene matches the target")
        bad = _beyond_recovery(stats, current, goal)
        if bad:
            return self.terminate(bad)
        if stats.false_positives:
            return self.remove(sorted(stats.false_positives), "remove an extra brick")
        if stats.false_negatives:
            return self.insert(goal, stats.false_negatives[0])
        misplaced = {**stats.connected, **stats.disconnected}
        ((brick, goal_id),) = misplaced.items()
        desired = inverse_rigid(stats.matching.transform) @ goal.pose[goal_id]
        shape = self.scene[brick].shape
        if brick in stats.connected or not _orientation_ok(shape.class_id, self.scene[brick].pose, desired):
            return self.rotate(brick, desired, connected=brick in stats.connected)
        return self.assemble(brick, goal_id, goal, stats, desired)

    def _recolored(self, assembly: Assembly) -> Assembly:
        if self.s.recolor is None:
            return assembly
        src, dst = self.s.recolor
        color = assembly.color.copy()
        color[(assembly.shape > 0) & (color == src)] = dst
        return Assembly(assembly.shape, color, assembly.pose, assembly.edges)

    # -- primitives ------------------------------------------------------------------------------

    def remove(self, restrict: list[int] | None, reason: str) -> ExpertLabel:
        """Disassemble options for the highest removable brick(s).

        Without a restriction the oldest (lowest-id) brick goes last, as in LTRON: RC scenes start
        from instance 1 at the origin, so rebuilding starts from the brick that lands there.
        """
        pool = restrict if restrict is not None else [i.id for i in self.scene.instances()]
        last = [min(pool)] if restrict is None and len(pool) > 1 else []
        levels: dict[float, list[int]] = defaultdict(list)
        for brick in pool:
            if brick not in last:
                levels[round(float(self.scene[brick].bounds[1, 1]), 3)].append(brick)
        ordered = [levels[y] for y in sorted(levels, reverse=True)] + [last]
        # First only bricks whose removal leaves the rest as connected as it was: a brick left floating
        # in an instruction could not be attached again in the make phase. Then any brick.
        for keep_connected in (True, False):
            for level in ordered:
                bricks = [b for b in level if not keep_connected or not self._splits(b)]
                options = [o for brick in bricks for o in self._removal_options(brick)]
                if options:
                    return self.cursor(options, reason)
        return self.terminate("no removable brick has a visible free connection point")

    def _splits(self, brick: int) -> bool:
        """Whether removing a brick would split its neighbours into more than one connected group."""
        neighbours = self.scene.connections.neighbours(brick)
        if len(neighbours) < 2:
            return False
        start = next(iter(neighbours))
        seen, stack = {brick, start}, [start]
        while stack:
            for nxt in self.scene.connections.neighbours(stack.pop()):
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append(nxt)
        return not neighbours <= seen

    def _removal_options(self, brick: int) -> list[_Option]:
        inst = self.scene[brick]
        shape = inst.shape
        free_by_direction: dict[tuple[float, ...], bool] = {}
        options = []
        directions = np.round(shape.snap_axes @ inst.pose[:3, :3].T * shape.snap_polarities[:, None], 6)
        for snap in shape.snaps:
            key = tuple(directions[snap.index].tolist())
            if key not in free_by_direction:
                # The sweep depends only on the release direction, so one check covers each direction.
                hit = self.scene.collision.slide_hit(shape, inst.pose, snap.index, ignore=brick)
                free_by_direction[key] = hit is None
            if free_by_direction[key] and self.maps[int(snap.polarity)].visible(brick, snap.index):
                options.append(_Option(Mode.DISASSEMBLE, click_button(snap.polarity), (brick, snap.index)))
        return options

    def insert(self, goal: Assembly, goal_id: int) -> ExpertLabel:
        code = int(goal.color[goal_id])
        if code not in self.s.colors:
            return self.terminate(f"colour {code} is not in the insert palette")
        return self.simple(
            Mode.INSERT,
            "add the missing brick",
            shape=int(goal.shape[goal_id]),
            color=self.s.colors.index(code),
        )

    def rotate(self, brick: int, desired: np.ndarray, connected: bool) -> ExpertLabel:
        """Rotate options: every visible pivot snap and rotation index that reaches the orientation."""
        inst = self.scene[brick]
        frame = self.s.axis_frame
        indices = set()
        for sym in inst.shape.symmetry_rotations:
            relative = frame.T @ desired[:3, :3] @ sym @ inst.pose[:3, :3].T @ frame
            try:
                indices.add(rotation_index(relative))
            except ValueError:
                continue
        indices.discard(0)
        options = []
        for snap in inst.shape.snaps:
            if not self.maps[int(snap.polarity)].visible(brick, snap.index):
                continue
            for index in sorted(indices):
                result = edits.rotate(
                    self.scene, brick, snap.index, ORTHOGONAL_ROTATIONS[index], frame, commit=False
                )
                if not result.ok or result.pose is None:
                    continue
                if connected and not poses_match(inst.shape.class_id, result.pose, desired):
                    continue  # about a correctly mated snap the rotation must land exactly in place
                options.append(
                    _Option(Mode.ROTATE, click_button(snap.polarity), (brick, snap.index), param=index)
                )
        if not options:
            return self.terminate(f"brick {brick} cannot be rotated into its target orientation")
        return self.cursor(options, "turn the brick to its target orientation")

    def assemble(
        self, brick: int, goal_id: int, goal: Assembly, stats: MatchStatistics, desired: np.ndarray
    ) -> ExpertLabel:
        """Pick-and-place along a missing target edge to a correctly placed neighbour, else translate.

        Snap ids of the goal's edges are mapped onto the current bricks by position, because a
        symmetric brick (or neighbour) may sit in an equivalent pose whose snaps are numbered otherwise.
        """
        inst = self.scene[brick]
        to_current = {g: p for p, g in stats.true_positives.items()}
        back = inverse_rigid(stats.matching.transform)
        live = goal.edges[:, goal.edges[0] == goal_id]
        options = []
        for _, other_goal, snap, other_snap in live.T.tolist():
            neighbour = to_current.get(other_goal)
            if neighbour is None:
                continue
            place = self._snap_at(
                neighbour, back @ goal.pose[other_goal], other_snap, int(goal.shape[other_goal])
            )
            if place is None or not self.maps[-int(inst.shape.snaps[snap].polarity)].visible(
                neighbour, place
            ):
                continue
            for pick in _equivalent_snaps(inst.shape, snap):
                polarity = int(inst.shape.snaps[pick].polarity)
                if not self.maps[polarity].visible(brick, pick):
                    continue
                result = edits.pick_and_place(self.scene, (brick, pick), (neighbour, place), commit=False)
                if (
                    result.ok
                    and result.pose is not None
                    and poses_match(inst.shape.class_id, result.pose, desired)
                ):
                    options.append(
                        _Option(Mode.ASSEMBLE, click_button(polarity), (brick, pick), (neighbour, place))
                    )
        if options:
            return self.cursor(options, "attach the brick along a missing connection")
        return self.translate(brick, desired)

    def _snap_at(self, instance: int, goal_pose: np.ndarray, goal_snap: int, class_id: int) -> int | None:
        """The current instance's snap lying where goal_snap of the goal brick (posed at goal_pose) lies."""
        shape = self.scene[instance].shape
        if shape.class_id != class_id:
            return None
        where = goal_pose[:3, :3] @ shape.snap_positions[goal_snap] + goal_pose[:3, 3]
        positions, _ = self.scene.connections.world_snaps(instance)
        polarity = shape.snap_polarities[goal_snap]
        close = np.flatnonzero(
            (np.abs(positions - where).max(axis=1) < 1.0) & (shape.snap_polarities == polarity)
        )
        return int(close[0]) if len(close) else None

    def translate(self, brick: int, desired: np.ndarray) -> ExpertLabel:
        """Translations that bring the brick closest to its target position (Manhattan distance)."""
        inst = self.scene[brick]
        frame = self.s.axis_frame
        now = float(np.abs(desired[:3, 3] - inst.pose[:3, 3]).sum())
        by_distance: dict[float, list[int]] = defaultdict(list)
        for index in range(NUM_TRANSLATIONS):
            axis, distance = translation(index)
            moved = inst.pose[:3, 3] + frame[:, axis] * distance
            left = round(float(np.abs(desired[:3, 3] - moved).sum()), 6)
            if left < now - 1e-6:
                by_distance[left].append(index)
        visible = [s for s in inst.shape.snaps if self.maps[int(s.polarity)].visible(brick, s.index)]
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
                            _Option(
                                Mode.TRANSLATE, click_button(snap.polarity), (brick, snap.index), param=index
                            )
                        )
            if options:
                return self.cursor(options, "move the brick toward its target position")
        return self.terminate(f"brick {brick} cannot be moved toward its target pose")


def _beyond_recovery(stats: MatchStatistics, current: Assembly, reference: Assembly) -> str:
    """Algorithm 1's TERMINATE EARLY test; empty when the expert can still plan."""
    misplaced = len(stats.connected) + len(stats.disconnected)
    if len(stats.false_negatives) > 1:
        return f"{len(stats.false_negatives)} bricks are missing"
    if misplaced > 1:
        return f"{misplaced} bricks are misplaced"
    if misplaced and len(current) != len(reference):
        return "a brick is misplaced while the brick counts differ"
    return ""


def _equivalent_snaps(shape: BrickShape, snap: int) -> list[int]:
    """Snaps that play the role of `snap` when the shape sits in a symmetric equivalent of a pose."""
    target = shape.snaps[snap]
    found: list[int] = []
    for sym in shape.symmetry_rotations:
        position, axis = sym.T @ target.position, sym.T @ target.axis
        close = (np.abs(shape.snap_positions - position).max(axis=1) < 1e-6) & (
            np.abs(shape.snap_axes - axis).max(axis=1) < 1e-6
        )
        found.extend(int(i) for i in np.flatnonzero(close & (shape.snap_polarities == target.polarity)))
    return sorted(set(found))


def _orientation_ok(class_id: int, pose: np.ndarray, desired: np.ndarray) -> bool:
    probe = desired.copy()
    probe[:3, 3] = pose[:3, 3]
    return poses_match(class_id, pose, probe)
