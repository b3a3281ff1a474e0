"""The expert's decision procedure: paper Algorithm 1 with LTRON's details (ltron-facts section 5).

Every label is computed from the state alone (no memory between calls), so the expert labels states
a learner reached as well as its own. docs/expert.md has the full account and the measured figures.

Break phase: one brick off per instruction. The removal order is:

1. wrong bricks first (a learner's insertions or moves), when there are any;
2. among bricks whose removal does not split their neighbours into separate groups: first those that
   could be rebuilt directly, i.e. one of the snaps they are attached to (their place snaps) would be
   drawn in the snap map of the state without them, seen as the make phase will rebuild it (moved by
   the transform that puts the oldest brick at the identity pose); top-down (highest top first), all
   bricks at one height equally good;
3. then those whose place snaps would be hidden, top-down: removed late, they are rebuilt early, while
   the free snaps that can serve as proxies for them (below) are still free;
4. the oldest brick (lowest id) last; then, if none of the above can be removed, any brick top-down.

The prediction runs the env's snap-map rule (free snaps drawn over mated ones, z-buffered among snaps
of one polarity) for every connection of the scene in one vectorised pass.

Make phase: insert the missing brick, turn it to its target orientation, then assemble it along a
missing connection to a correctly placed neighbour. When no place snap is drawn (a wheel pin on the far
side of an axle plate, behind the chassis' free studs), the brick is translated into place: translate
offsets reach exactly the multiples of LATTICE = 4 LDU, so a brick off that lattice of its target is
first attached to another visible free snap of the same kind that puts it on the lattice (a proxy: the
near pin for a far wheel), lifted off (an assemble released on the background keeps x and z and
lifts by whole bricks) when it cannot be turned where it hangs, turned about a snap that keeps it on
the lattice (rotations that do come first whenever a brick is turned), and then moved along the
shortest feasible sequence of translations, every step of which must click a snap that the predicted
snap map draws and that is free to slide off before and after.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from common.bricks.rotations import ORTHOGONAL_ROTATIONS, inverse_rigid, rotation_index
from common.env.cursor import click_button
from common.env.spaces import Mode, Phase
from common.expert.labels import LabelBuilder, Option, SnapMaps, equivalent_snaps, orientation_ok
from common.expert.placement import PlacementPlanner
from common.expert.state import ExpertLabel, ExpertState
from common.expert.visibility import SnapCloud, place_visibility
from common.metrics.matching import match_assemblies, poses_match
from common.metrics.statistics import MatchStatistics, match_statistics
from common.scene import edits
from common.scene.assembly import Assembly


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
    """One labelling pass: the phases of Algorithm 1 over one state.

    The caches of the state live in its parts: the indexed snap maps, the label builder (which draws
    among equal options with rng) and the placement planner (snap cloud, slide checks).
    """

    def __init__(self, state: ExpertState, rng: np.random.Generator) -> None:
        self.s = state
        self.scene = state.scene
        self.maps = SnapMaps(state)
        self.labels = LabelBuilder(self.maps, rng)
        self.placement = PlacementPlanner(state, self.maps, self.labels)

    # -- the procedure ---------------------------------------------------------------------------

    def run(self) -> ExpertLabel:
        current = self.scene.assembly()
        if self.s.phase == Phase.BREAK:
            return self.break_phase(current)
        return self.make_phase(current)

    def break_phase(self, current: Assembly) -> ExpertLabel:
        if not self.s.stack:
            return self.labels.terminate("break phase with an empty instruction stack")
        reference = self.s.stack[-1]
        stats = match_statistics(current, reference)
        bad = _beyond_recovery(stats, current, reference)
        if bad:
            return self.labels.terminate(bad)
        removed = len(reference) - len(current)
        if removed > 1 or removed < 0:
            return self.labels.terminate(f"{removed} bricks changed since the last instruction")
        if len(current) == 0:
            return self.labels.simple(Mode.PHASE, "everything is taken apart")
        if removed == 1:
            return self.labels.simple(Mode.PUSH, "record the brick just removed")
        # Wrong bricks (a learner's insertions or moves) go first; then top-down, the oldest brick last.
        wrong = set(stats.false_positives) | set(stats.connected) | set(stats.disconnected)
        return self.remove(sorted(wrong) if wrong else None, "take the next brick off")

    def make_phase(self, current: Assembly) -> ExpertLabel:
        goal = self._recolored(self.s.stack[-1]) if self.s.stack else self.s.target
        stats = match_statistics(current, goal)
        if stats.perfect:
            if self.s.stack:
                return self.labels.simple(Mode.POP, "the scene matches the top instruction")
            return self.labels.simple(Mode.DONE, "the scene matches the target")
        bad = _beyond_recovery(stats, current, goal)
        if bad:
            return self.labels.terminate(bad)
        if stats.false_positives:
            return self.remove(sorted(stats.false_positives), "remove an extra brick")
        if stats.false_negatives:
            return self.insert(goal, stats.false_negatives[0])
        misplaced = {**stats.connected, **stats.disconnected}
        ((brick, goal_id),) = misplaced.items()
        desired = inverse_rigid(stats.matching.transform) @ goal.pose[goal_id]
        edges = self._missing_edges(brick, goal_id, goal, stats)
        # Connected by position, not by snap id: on a symmetric neighbour (an axle plate turned by 180
        # degrees) the same snap id may lie on the other side.
        shape = self.scene[brick].shape
        attached = {place: own for own, place in self.scene.connections.edges_of(brick).items()}
        if any(attached.get(place, -1) in equivalent_snaps(shape, snap) for snap, place in edges):
            return self.rotate(brick, desired, connected=True)
        if not orientation_ok(shape.class_id, self.scene[brick].pose, desired):
            return self.rotate(brick, desired, connected=False)
        return self.assemble(brick, desired, edges, stats)

    def _recolored(self, assembly: Assembly) -> Assembly:
        if self.s.recolor is None:
            return assembly
        src, dst = self.s.recolor
        color = assembly.color.copy()
        color[(assembly.shape > 0) & (color == src)] = dst
        return Assembly(assembly.shape, color, assembly.pose, assembly.edges)

    # -- primitives ------------------------------------------------------------------------------

    def remove(self, restrict: list[int] | None, reason: str) -> ExpertLabel:
        """Disassemble options for the best removable brick(s): see the module docstring for the order.

        Without a restriction the oldest (lowest-id) brick goes last, as in LTRON: RC scenes start
        from instance 1 at the origin, so rebuilding starts from the brick that lands there.
        """
        pool = restrict if restrict is not None else [i.id for i in self.scene.instances()]
        last = [min(pool)] if restrict is None and len(pool) > 1 else []
        hidden = self._rebuild_hidden() if restrict is None else set()
        # First only bricks whose removal leaves the rest as connected as it was: a brick left floating
        # in an instruction could not be attached again in the make phase. Then any brick.
        for keep_connected in (True, False):
            tiers: tuple[list[int], list[int]] = ([], [])
            for brick in pool:
                if brick not in last:
                    tiers[int(keep_connected and brick in hidden)].append(brick)
            for tier in tiers:
                levels: dict[float, list[int]] = defaultdict(list)
                for brick in tier:
                    levels[round(float(self.scene[brick].bounds[1, 1]), 3)].append(brick)
                for y in sorted(levels, reverse=True):
                    bricks = [b for b in levels[y] if not keep_connected or not self._splits(b)]
                    options = [o for brick in bricks for o in self._removal_options(brick)]
                    if options:
                        return self.labels.cursor(options, reason)
            options = [o for brick in last for o in self._removal_options(brick)]
            if options:
                return self.labels.cursor(options, reason)
        return self.labels.terminate("no removable brick has a visible free connection point")

    def _rebuild_hidden(self) -> set[int]:
        """Bricks none of whose place snaps would show when rebuilding them, were they removed now."""
        if self.s.camera is None or not len(self.scene):
            return set()
        cloud = SnapCloud(self.scene, self.s.camera, self._rebuild_frame())
        return {brick for brick, shown in place_visibility(cloud).items() if not shown}

    def _rebuild_frame(self) -> np.ndarray:
        """The transform from this scene's frame to the one the make phase will rebuild it in.

        The make phase starts by inserting the oldest brick, which lands at the identity pose, and then
        places every brick by the matching of the rebuilt scene to the instruction's assembly; so the
        rebuilt scene is this one moved by the inverse of the transform matching that first brick.
        """
        first = self.scene[min(i.id for i in self.scene.instances())]
        shape = np.array([0, first.shape.class_id], dtype=np.int64)
        color = np.array([0, first.color], dtype=np.int64)
        edges = np.zeros((4, 0), dtype=np.int64)
        placed = Assembly(shape, color, np.stack([np.eye(4), np.eye(4)]), edges)
        original = Assembly(shape, color, np.stack([np.eye(4), first.pose]), edges)
        return inverse_rigid(match_assemblies(placed, original).transform)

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

    def _removal_options(self, brick: int) -> list[Option]:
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
            if free_by_direction[key] and self.maps.visible(brick, snap.index):
                options.append(Option(Mode.DISASSEMBLE, click_button(snap.polarity), (brick, snap.index)))
        return options

    def insert(self, goal: Assembly, goal_id: int) -> ExpertLabel:
        code = int(goal.color[goal_id])
        if code not in self.s.colors:
            return self.labels.terminate(f"colour {code} is not in the insert palette")
        return self.labels.simple(
            Mode.INSERT,
            "add the missing brick",
            shape=int(goal.shape[goal_id]),
            color=self.s.colors.index(code),
        )

    def rotate(self, brick: int, desired: np.ndarray, connected: bool) -> ExpertLabel:
        """Rotate options: every visible pivot snap and rotation index that reaches the orientation.

        Rotations that leave the brick on the translate lattice of its target position come first (the
        brick may have to be translated into place). An attached brick on that lattice whose every
        rotation leaves it (a rotation about the snap it hangs on would swing it into its neighbour) is
        lifted off instead.
        """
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
        options, on_lattice = [], []
        for snap in inst.shape.snaps:
            if not self.maps.visible(brick, snap.index):
                continue
            for index in sorted(indices):
                result = edits.rotate(
                    self.scene, brick, snap.index, ORTHOGONAL_ROTATIONS[index], frame, commit=False
                )
                if not result.ok or result.pose is None:
                    continue
                if connected and not poses_match(inst.shape.class_id, result.pose, desired):
                    continue  # about a correctly mated snap the rotation must land exactly in place
                option = Option(Mode.ROTATE, click_button(snap.polarity), (brick, snap.index), param=index)
                options.append(option)
                if self.placement.lattice_moves(result.pose, desired) is not None:
                    on_lattice.append(option)
        if on_lattice:
            return self.labels.cursor(on_lattice, "turn the brick to its target orientation")
        if self.placement.lattice_moves(inst.pose, desired) is not None:
            if self.scene.connections.edges_of(brick):
                lift = self.placement.lift_options(brick)
                if lift:
                    return self.labels.cursor(
                        lift, "lift the brick off to turn it on the lattice of its target"
                    )
        if not options:
            return self.labels.terminate(f"brick {brick} cannot be rotated into its target orientation")
        return self.labels.cursor(options, "turn the brick to its target orientation")

    def _missing_edges(
        self, brick: int, goal_id: int, goal: Assembly, stats: MatchStatistics
    ) -> list[tuple[int, tuple[int, int]]]:
        """A misplaced brick's target connections to correctly placed ones: (snap, (neighbour, its snap)).

        Snap ids of the goal's edges are mapped onto the current bricks by position, because a
        symmetric brick (or neighbour) may sit in an equivalent pose whose snaps are numbered otherwise.
        """
        to_current = {g: p for p, g in stats.true_positives.items()}
        back = inverse_rigid(stats.matching.transform)
        live = goal.edges[:, goal.edges[0] == goal_id]
        out = []
        for _, other_goal, snap, other_snap in live.T.tolist():
            neighbour = to_current.get(other_goal)
            if neighbour is None:
                continue
            place = self._snap_at(
                neighbour, back @ goal.pose[other_goal], other_snap, int(goal.shape[other_goal])
            )
            if place is not None:
                out.append((snap, (neighbour, place)))
        return out

    def assemble(
        self,
        brick: int,
        desired: np.ndarray,
        edges: list[tuple[int, tuple[int, int]]],
        stats: MatchStatistics,
    ) -> ExpertLabel:
        """Pick-and-place along a missing target edge to a correctly placed neighbour, else approach.

        When no such place snap is visible (a wheel pin behind the chassis' free studs), the brick is
        translated into place; off the translate lattice of its target it is first attached to some
        other visible snap (a proxy) that puts it on that lattice.
        """
        inst = self.scene[brick]
        options = []
        stuck = False
        for snap, place in edges:
            if not self.maps.visible(*place):
                continue
            for pick in equivalent_snaps(inst.shape, snap):
                if not self.maps.visible(brick, pick):
                    continue
                if not self.placement.slides_free(brick, inst.pose, pick):
                    stuck = True  # it could be attached, were it not wedged where it floats
                    continue
                result = edits.pick_and_place(self.scene, (brick, pick), place, commit=False)
                if (
                    result.ok
                    and result.pose is not None
                    and poses_match(inst.shape.class_id, result.pose, desired)
                ):
                    polarity = int(inst.shape.snaps[pick].polarity)
                    options.append(Option(Mode.ASSEMBLE, click_button(polarity), (brick, pick), place))
        if options:
            return self.labels.cursor(options, "attach the brick along a missing connection")
        if stuck and not self.scene.connections.edges_of(brick):
            lift = self.placement.lift_options(brick)
            if lift:
                return self.labels.cursor(lift, "lift the brick clear of the bricks in its way")
        hidden = [place for _, place in edges if not self.maps.visible(*place)]
        cloud = self.placement.cloud()
        if hidden and (cloud is None or any(cloud.visible(hidden, brick))):
            # The brick itself hides a place snap: moving it toward its target uncovers it.
            return self.placement.translate(brick, desired)
        if self.placement.lattice_moves(inst.pose, desired) is not None:
            planned = self.placement.planned_translation(brick, desired)
            if planned is not None:
                return planned
        else:
            proxy = self.placement.proxy(brick, desired, stats, {place for _, place in edges})
            if proxy is not None:
                return proxy
        return self.placement.translate(brick, desired)

    # -- planning moves off the connections the target has -----------------------------------------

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
