"""The Break-and-Make gymnasium environment: break a model, remember it, rebuild it from memory."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from common.bricks.catalog import catalog, shape_by_id
from common.bricks.rotations import ORTHOGONAL_ROTATIONS
from common.env import spaces
from common.env.config import EnvConfig
from common.env.instructions import InstructionStack
from common.env.scenes import open_scenes
from common.env.state import EnvState
from common.errors import EnvOptionError, EnvUsageError
from common.metrics.scores import Scores, score
from common.metrics.statistics import match_statistics
from common.render.camera import Camera
from common.render.protocol import RenderOutput, SceneRenderer
from common.render.renderer import Renderer, render_view
from common.scene import edits
from common.scene.assembly import Assembly
from common.scene.scene import Scene

RESET_OPTIONS = ("index", "scene")
"""reset(options=...) keys: `index` (int) picks scene i of the split; `scene` (a Scene) starts from a copy."""


class BreakAndMakeEnv(gym.Env[dict[str, Any], dict[str, Any]]):
    """LEGO Break and Make (LTRON, ECCV'24 variant) with an explicit instruction stack.

    ## Description
    Each episode shows an unseen assembly. In the break phase the agent takes it apart and may
    push images of the scene onto an instruction stack; the phase switch clears the scene; in the
    make phase it rebuilds the assembly, popping instructions as it matches them, then says done.

    ## Action Space
    A Dict (see `common.env.spaces.action_space`): `mode` picks the primitive, which reads only
    its own keys. ROTATE (click snap, `rotation` of 24 axis-aligned rotations in the camera-aligned
    frame, pivoting at the snap); TRANSLATE (click snap, `translation` of 30: 3 camera-aligned axes x
    2 signs x {8, 20, 24, 48, 80} LDU); INSERT (`shape` class id, `color` palette index; floats above
    the scene); ASSEMBLE (click snap, release snap, or release on background to lift the brick);
    DISASSEMBLE (click snap); PUSH; POP; PHASE (break -> make, clears the scene); DONE. `button`
    selects the polarity: 1 clicks the stud map and releases on the anti-stud map, 0 the reverse.
    Clicks read the snap maps of the observation the agent saw.

    ## Observation Space
    `image` and `target_image` (H x W x 3 uint8; the target is the top of the instruction stack,
    zeros when empty), `phase` (0 break, 1 make); optionally `pos_snaps`/`neg_snaps` (H x W x 2
    int32 of (instance id, snap id)), `recolor` (from, to palette indices) and the assemblies.

    ## Rewards
    Zero in the break phase. In the make phase, the decrease of LTRON's error (misplaced-connected
    + 2 misplaced-disconnected + FP + 3 FN against the target) divided by 3 N_target, so a make phase
    sums to 1 - final error / (3 N).

    ## Starting State
    A scene from the dataset split (random, or `options={"index": i}`), the camera centred on its
    rounded bounding box, the stack holding the initial image and assembly.

    ## Episode End
    Terminated by DONE. Truncated at `max_steps`, after `max_steps_without_instruction` steps
    without push or pop, or `max_steps_unchanged` steps without a scene change (options). The last
    step's info has `scores` (F1b, F1e, F1a, AED of `prediction()`, which is empty when the make
    phase was never reached); stepping on without reset() raises EnvUsageError.

    ## Arguments
    The fields of `common.env.config.EnvConfig`, as keyword arguments; `renderer` replaces the EGL
    renderer with any `common.render.protocol.SceneRenderer` of the image size (tests use a fake).

    ## Version History
    - v0: first version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self, render_mode: str | None = None, renderer: SceneRenderer | None = None, **options: Any
    ) -> None:
        self.config = EnvConfig(**options)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        cfg = self.config
        if cfg.dataset_path is not None:
            self.scenes = open_scenes(path=cfg.dataset_path)
        else:
            self.scenes = open_scenes(cfg.dataset, cfg.dataset_seed)
        self.colors: tuple[int, ...] = tuple(self.scenes.colors)
        """Palette: the insert action's `color` index selects an LDraw code from this tuple."""
        size = self.config.image_size
        self.max_class_id = catalog().max_class_id
        self.action_space = spaces.action_space(size, size, self.max_class_id, len(self.colors))
        self.observation_space = spaces.observation_space(
            size,
            size,
            snap_maps=self.config.snap_maps,
            assemblies=self.config.assemblies,
            recolor_colors=len(self.colors) if self.config.selective_modification else None,
            max_instances=self.config.max_instances,
            max_edges=self.config.max_edges,
            max_class_id=self.max_class_id,
        )
        if renderer is not None and (renderer.width, renderer.height) != (size, size):
            raise ValueError(
                f"renderer draws {renderer.width}x{renderer.height}, the env needs {size}x{size}"
            )
        self._owns_renderer = renderer is None
        self.renderer: SceneRenderer = renderer or Renderer(
            size, size, occlude_snaps=self.config.occlude_snaps
        )
        self.scene = Scene()
        self.stack = InstructionStack()
        self.phase = spaces.Phase.BREAK
        self.recolor: tuple[int, int] | None = None
        self.initial_assembly = Assembly.empty()
        self.target_assembly = Assembly.empty()
        self._base_camera = Camera.default(width=size, height=size)
        self.camera = self._base_camera
        self._frame: RenderOutput | None = None
        self._steps = self._since_instruction = self._unchanged = 0
        self._error = 0
        self._ended = False
        self.scene_index = -1

    # -- gymnasium API -------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Start an episode on a random scene of the split.

        Args:
            options: {"index": i} picks scene i of the split; {"scene": Scene} starts from a copy of
                a given scene instead (e.g. one read from an LDraw file; scene_index is then -1).
        """
        super().reset(seed=seed)
        self.scene, index = self._start_scene(options)
        self.scene_index = index
        self.initial_assembly = self.scene.assembly()
        self.recolor = None
        self.target_assembly = self.initial_assembly
        if self.config.selective_modification:
            self.recolor = self._draw_recolor()
            self.target_assembly = _recolored(self.initial_assembly, *(self.colors[i] for i in self.recolor))
        self.phase = spaces.Phase.BREAK
        self._base_camera = Camera.for_scene(self.scene, self.config.image_size, self.config.image_size)
        self.camera = self._jiggle()
        self._steps = self._since_instruction = self._unchanged = 0
        self._error = 0
        self._ended = False
        self._frame = self.renderer.render(self.scene, self.camera)
        self.stack.clear()
        self.stack.push(self._frame.image, self.initial_assembly)
        info = {"scene_index": index, "ok": True, "code": spaces.Code.RESET, "reason": "", "mode": None}
        return self._observation(), info

    def step(self, action: dict[str, Any]) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Apply one primitive; a failed or malformed action changes nothing and says why in info.

        The step that ends the episode (terminated or truncated) adds `info["scores"]`: the paper's
        metrics of the final prediction (see `scores`). Stepping again before reset() raises
        EnvUsageError.
        """
        self._current_frame()  # raises before the first reset
        if self._ended:
            raise EnvUsageError("the episode has ended (terminated or truncated): call reset() first")
        version = self.scene.version
        mode: spaces.Mode | None = None
        try:
            mode = spaces.action_mode(action)
            result = self._apply(mode, action)
        except spaces.BadAction as exc:
            result = edits.EditResult(False, spaces.Code.BAD_ACTION, str(exc))
        mode_name = mode.name.lower() if mode is not None else None
        self._steps += 1
        terminated = result.ok and mode == spaces.Mode.DONE
        if result.ok and mode in (spaces.Mode.PUSH, spaces.Mode.POP):
            self._since_instruction = 0
        else:
            self._since_instruction += 1
        self._unchanged = 0 if self.scene.version != version else self._unchanged + 1
        if self.config.camera_motion:
            self.camera = self._jiggle()
        self._frame = self.renderer.render(self.scene, self.camera)
        reward = self._reward() if self.scene.version != version else 0.0
        truncated = not terminated and self._truncated()
        info: dict[str, Any] = {
            "ok": result.ok,
            "code": spaces.Code(result.code),
            "reason": result.reason,
            "mode": mode_name,
            "phase": int(self.phase),
            "stack_size": len(self.stack),
            "steps": self._steps,
            "scene_index": self.scene_index,
        }
        if terminated or truncated:
            self._ended = True
            info["scores"] = self.scores().as_dict()
        return self._observation(), reward, terminated, truncated, info

    def state(self) -> EnvState:
        """The public snapshot of the env after reset() or step() (what the expert reads)."""
        frame = self._current_frame()
        return EnvState(
            scene=self.scene,
            stack=tuple(self.stack.assemblies()),
            target=self.target_assembly,
            initial=self.initial_assembly,
            phase=spaces.Phase(self.phase),
            pos_snaps=frame.pos_snaps,
            neg_snaps=frame.neg_snaps,
            camera=self.camera,
            colors=self.colors,
            recolor=self.recolor,
            steps=self._steps,
            scene_index=self.scene_index,
            ended=self._ended,
        )

    def prediction(self) -> Assembly:
        """What the episode has built: the scene in the make phase, the empty assembly before it (LTRON).

        An episode that never reached the make phase built nothing, however intact the model it was
        shown still is, so DONE in the break phase scores as an empty rebuild.
        """
        return self.scene.assembly() if self.phase == spaces.Phase.MAKE else Assembly.empty()

    def scores(self) -> Scores:
        """F1b, F1e, F1a and AED of `prediction` against the target: the one place episodes are scored."""
        return score(self.prediction(), self.target_assembly)

    def render(self) -> np.ndarray | None:
        """A 512 x 512 view of the current scene for people (render_mode="rgb_array")."""
        if self.render_mode != "rgb_array":
            return None
        return render_view(self.scene, self.camera, size=512)

    def close(self) -> None:
        """Release the renderer, if the env created it (one passed in belongs to the caller)."""
        if self._owns_renderer:
            self.renderer.close()

    # -- primitives ----------------------------------------------------------------------------

    def _apply(self, mode: spaces.Mode, action: dict[str, Any]) -> edits.EditResult:
        """Run one well-formed primitive; raises spaces.BadAction for a malformed field."""
        if mode == spaces.Mode.INSERT:
            return self._insert(
                spaces.integer("shape", action["shape"]), spaces.integer("color", action["color"])
            )
        if mode == spaces.Mode.PUSH:
            self.stack.push(self._current_frame().image, self.scene.assembly())
            return edits.EditResult(True)
        if mode == spaces.Mode.POP:
            if self.stack.pop():
                return edits.EditResult(True)
            return edits.EditResult(False, spaces.Code.EMPTY_STACK, "the instruction stack is empty")
        if mode == spaces.Mode.PHASE:
            if self.phase == spaces.Phase.MAKE:
                return edits.EditResult(
                    False, spaces.Code.WRONG_PHASE, "already in the make phase (use done to finish)"
                )
            self.phase = spaces.Phase.MAKE
            self.scene.clear()
            self._error = match_statistics(self.scene.assembly(), self.target_assembly).error
            return edits.EditResult(True)
        if mode == spaces.Mode.DONE:
            return edits.EditResult(True)
        button = spaces.integer("button", action["button"])
        if button not in (0, 1):
            raise spaces.BadAction(f"button must be 0 or 1, got {button}")
        size = self.config.image_size
        click_pixel = spaces.pixel("click", action["click"], size, size)
        parameter = self._parameter(mode, action)
        release_pixel = (
            spaces.pixel("release", action["release"], size, size) if mode == spaces.Mode.ASSEMBLE else None
        )
        click = self._read_snap(click_pixel, stud=button == 1)
        if click is None:
            return edits.EditResult(
                False, spaces.Code.NO_SNAP, f"the click {click_pixel} is not on a connection point"
            )
        if mode == spaces.Mode.DISASSEMBLE:
            return edits.remove(self.scene, *click)
        if release_pixel is not None:
            return edits.pick_and_place(self.scene, click, self._read_snap(release_pixel, stud=button == 0))
        frame = self.camera.axis_frame()
        if mode == spaces.Mode.ROTATE:
            return edits.rotate(self.scene, *click, ORTHOGONAL_ROTATIONS[parameter], frame)
        axis, distance = spaces.translation(parameter)
        return edits.translate(self.scene, *click, axis, distance, frame)

    @staticmethod
    def _parameter(mode: spaces.Mode, action: dict[str, Any]) -> int:
        """The rotation or translation index of a rotate or translate action (0 for other modes)."""
        if mode == spaces.Mode.ROTATE:
            index = spaces.integer("rotation", action["rotation"])
            if not 0 < index < spaces.NUM_ROTATIONS:
                raise spaces.BadAction(
                    f"rotation must be 1..{spaces.NUM_ROTATIONS - 1} (0 is the identity), got {index}"
                )
            return index
        if mode == spaces.Mode.TRANSLATE:
            index = spaces.integer("translation", action["translation"])
            if not 0 <= index < spaces.NUM_TRANSLATIONS:
                raise spaces.BadAction(f"translation must be 0..{spaces.NUM_TRANSLATIONS - 1}, got {index}")
            return index
        return 0

    def _start_scene(self, options: dict[str, Any] | None) -> tuple[Scene, int]:
        """The scene an episode starts from and its dataset index (-1 for a given scene)."""
        options = {} if options is None else options
        if not isinstance(options, dict):
            raise EnvOptionError(f"reset options must be a dict, got {type(options).__name__}")
        unknown = sorted(str(k) for k in options if k not in RESET_OPTIONS)
        if unknown:
            raise EnvOptionError(f"unknown reset option(s) {unknown}; valid: {', '.join(RESET_OPTIONS)}")
        if "scene" in options and "index" in options:
            raise EnvOptionError("give reset either 'scene' or 'index', not both")
        if "scene" in options:
            scene = options["scene"]
            if not isinstance(scene, Scene):
                raise EnvOptionError(f"reset option 'scene' must be a Scene, got {type(scene).__name__}")
            return scene.copy(), -1
        if "index" in options:
            try:
                index = spaces.integer("reset option 'index'", options["index"])
            except spaces.BadAction as exc:
                raise EnvOptionError(str(exc)) from None
        else:
            index = int(self.np_random.integers(self.scenes.count(self.config.split)))
        return self.scenes.scene(self.config.split, index), index

    def _insert(self, class_id: int, color_index: int) -> edits.EditResult:
        if not 1 <= class_id <= self.max_class_id:
            raise spaces.BadAction(f"shape must be a class id 1..{self.max_class_id}, got {class_id}")
        if not 0 <= color_index < len(self.colors):
            raise spaces.BadAction(
                f"color must be a palette index 0..{len(self.colors) - 1}, got {color_index}"
            )
        if len(self.scene) >= self.config.max_instances:
            return edits.EditResult(
                False, spaces.Code.FULL, f"the scene holds max_instances={self.config.max_instances}"
            )
        return edits.insert(self.scene, shape_by_id(class_id), self.colors[color_index])

    def _read_snap(self, pixel: tuple[int, int], stud: bool) -> tuple[int, int] | None:
        row, col = pixel
        frame = self._current_frame()
        instance, snap = (frame.pos_snaps if stud else frame.neg_snaps)[row, col].tolist()
        return (instance, snap) if instance > 0 else None

    # -- bookkeeping ---------------------------------------------------------------------------

    def _current_frame(self) -> RenderOutput:
        if self._frame is None:
            raise RuntimeError("call reset() before step()")
        return self._frame

    def _jiggle(self) -> Camera:
        if not self.config.camera_motion:
            return self._base_camera
        return self._base_camera.jiggled(self.np_random)

    def _draw_recolor(self) -> tuple[int, int]:
        present = sorted({int(c) for c in self.initial_assembly.color[self.initial_assembly.instance_ids]})
        choices = [i for i, code in enumerate(self.colors) if code in present]
        src = int(choices[self.np_random.integers(len(choices))])
        others = [i for i in range(len(self.colors)) if i != src]
        return src, int(others[self.np_random.integers(len(others))])

    def _reward(self) -> float:
        if self.phase != spaces.Phase.MAKE:
            return 0.0
        error = match_statistics(self.scene.assembly(), self.target_assembly).error
        reward = (self._error - error) / (3.0 * max(len(self.target_assembly), 1))
        self._error = error
        return float(reward)

    def _truncated(self) -> bool:
        cfg = self.config
        return (
            self._steps >= cfg.max_steps
            or (
                cfg.max_steps_without_instruction is not None
                and self._since_instruction > cfg.max_steps_without_instruction
            )
            or (cfg.max_steps_unchanged is not None and self._unchanged >= cfg.max_steps_unchanged)
        )

    def _observation(self) -> dict[str, Any]:
        frame = self._current_frame()
        top = self.stack.top
        # Copies: frames are cached and reused, and callers may keep or modify what they receive.
        obs: dict[str, Any] = {
            "image": frame.image.copy(),
            "target_image": top.image.copy() if top is not None else np.zeros_like(frame.image),
            "phase": int(self.phase),
        }
        if self.config.snap_maps:
            obs["pos_snaps"], obs["neg_snaps"] = frame.pos_snaps.copy(), frame.neg_snaps.copy()
        if self.recolor is not None:
            obs["recolor"] = np.array(self.recolor, dtype=np.int64)
        if self.config.assemblies:
            target = top.assembly if top is not None else Assembly.empty()
            if self.recolor is not None and self.phase == spaces.Phase.MAKE:
                target = _recolored(target, *(self.colors[i] for i in self.recolor))
            for key, value in (
                ("assembly", self.scene.assembly()),
                ("target_assembly", target),
                ("initial_assembly", self.initial_assembly),
            ):
                obs[key] = self._pad(value)
        return obs

    def _pad(self, assembly: Assembly) -> dict[str, np.ndarray]:
        cfg = self.config
        edges = assembly.edges[:, : cfg.max_edges]  # a cap, not an error: observations must not raise
        padded = Assembly(assembly.shape, assembly.color, assembly.pose, edges).padded(
            cfg.max_instances, cfg.max_edges
        )
        return {"shape": padded.shape, "color": padded.color, "pose": padded.pose, "edges": padded.edges}


def _recolored(assembly: Assembly, from_code: int, to_code: int) -> Assembly:
    color = assembly.color.copy()
    color[(assembly.shape > 0) & (color == from_code)] = to_code
    return Assembly(assembly.shape, color, assembly.pose, assembly.edges)
