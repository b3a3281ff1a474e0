"""The observation camera: LTRON's fixed viewpoint, optional jiggle, projection to pixels (pure numpy).

Conventions: world +Y is up, LDU. The camera orbits ``centre`` at ``distance``; ``azimuth`` turns it
about world +Y (0 = on the +Z side of the centre, pi/2 = on the +X side) and ``elevation`` lifts it
above the centre (positive = looking down). Its pose is OpenGL's: it looks along its own -Z with +Y up,
so ``pose = T(centre) @ R_y(azimuth) @ R_x(-elevation) @ T(0, 0, distance)``, which is LTRON's
``FixedViewpointComponent`` (whose elevation sign is flipped: -30 deg there is 30 deg above here).

Pixels are (row, col) with (0, 0) the centre of the top-left pixel, as in the rendered arrays.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from common.bricks.rotations import ORTHOGONAL_ROTATIONS

if TYPE_CHECKING:
    from common.scene.scene import Scene

DEFAULT_AZIMUTH = math.radians(135.0)
DEFAULT_ELEVATION = math.radians(30.0)
DEFAULT_DISTANCE = 450.0
DEFAULT_FOV = math.radians(60.0)
CENTRE_GRID = (20.0, 8.0, 20.0)
"""LDU grid the scene-box centre is rounded to at reset (stud pitch, plate height, stud pitch)."""


def _rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def rounded_centre(bounds: np.ndarray | None) -> tuple[float, float, float]:
    """Centre of a (2, 3) box rounded to the (20, 8, 20) LDU grid; the origin for None (empty scene)."""
    if bounds is None:
        return (0.0, 0.0, 0.0)
    centre = (np.asarray(bounds[0], dtype=np.float64) + np.asarray(bounds[1], dtype=np.float64)) / 2.0
    grid = np.asarray(CENTRE_GRID)
    rounded = np.round(centre / grid) * grid + 0.0  # + 0.0 turns -0.0 into 0.0
    return (float(rounded[0]), float(rounded[1]), float(rounded[2]))


@dataclass(frozen=True)
class Camera:
    """A perspective camera orbiting a centre point; immutable and hashable (renderers cache on it).

    Attributes:
        azimuth: radians about world +Y; 0 puts the camera on the +Z side of the centre.
        elevation: radians above the centre (positive = looking down).
        distance: LDU from the centre.
        fov: vertical field of view, radians.
        centre: the point looked at, LDU.
        width: image width, pixels.
        height: image height, pixels.
        near: near clipping distance, LDU.
        far: far clipping distance, LDU.

    Example:
        cam = Camera.for_scene(scene)  # LTRON's fixed view of the scene
        step_cam = cam.jiggled(rng)  # camera-motion ablation: a fresh jiggle of the base camera per step
        rows_cols, depth = cam.project(points)
    """

    azimuth: float
    elevation: float
    distance: float
    fov: float
    centre: tuple[float, float, float]
    width: int = 128
    height: int = 128
    near: float = 10.0
    far: float = 50000.0

    def __post_init__(self) -> None:
        centre = tuple(float(c) for c in self.centre)
        if len(centre) != 3:
            raise ValueError(f"centre must have 3 coordinates, got {self.centre!r}")
        object.__setattr__(self, "centre", centre)
        if self.width < 1 or self.height < 1:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not 0.0 < self.fov < math.pi:
            raise ValueError(f"fov must be in (0, pi) radians, got {self.fov}")
        if not 0.0 < self.near < self.far:
            raise ValueError(f"need 0 < near < far, got near={self.near}, far={self.far}")
        if self.distance <= 0.0:
            raise ValueError(f"distance must be positive, got {self.distance}")

    # ------------------------------------------------------------------ constructors

    @classmethod
    def default(
        cls, centre: tuple[float, float, float] = (0.0, 0.0, 0.0), width: int = 128, height: int = 128
    ) -> Camera:
        """LTRON's fixed viewpoint: azimuth 135 deg, 30 deg above, 450 LDU, fov 60 deg, near 10, far 50000."""
        return cls(
            azimuth=DEFAULT_AZIMUTH,
            elevation=DEFAULT_ELEVATION,
            distance=DEFAULT_DISTANCE,
            fov=DEFAULT_FOV,
            centre=centre,
            width=width,
            height=height,
        )

    @classmethod
    def for_scene(cls, scene: Scene, width: int = 128, height: int = 128) -> Camera:
        """The default camera centred on the scene's bounding-box centre rounded to the (20, 8, 20) grid."""
        return cls.default(rounded_centre(scene.bounds()), width, height)

    def jiggled(self, rng: np.random.Generator, angle: float = 0.1, offset: float = 10.0) -> Camera:
        """This camera moved by uniform noise: azimuth and elevation +-angle rad, centre +-offset LDU each.

        The noise is relative to self; LTRON jiggles the reset camera afresh every step, so keep the base
        camera and call ``base.jiggled(rng)`` per step rather than chaining jiggles. Draws, in order:
        azimuth, elevation, then the three centre offsets.
        """
        d_az, d_el = rng.uniform(-angle, angle, size=2)
        d_centre = rng.uniform(-offset, offset, size=3)
        centre = tuple(float(c + d) for c, d in zip(self.centre, d_centre, strict=True))
        return replace(
            self,
            azimuth=self.azimuth + float(d_az),
            elevation=self.elevation + float(d_el),
            centre=(centre[0], centre[1], centre[2]),
        )

    def with_size(self, width: int, height: int) -> Camera:
        """The same view at another image size (same vertical fov, aspect from the new size)."""
        return replace(self, width=int(width), height=int(height))

    # ------------------------------------------------------------------ matrices

    # Matrices are computed once per camera (cached_property writes to the instance __dict__, which a
    # frozen dataclass allows) and returned read-only, since the same arrays are handed out every time.

    @functools.cached_property
    def rotation(self) -> np.ndarray:
        """3x3 camera-to-world rotation: columns are the camera's right, up and backward axes in the world."""
        return _read_only(_rot_y(self.azimuth) @ _rot_x(-self.elevation))

    @functools.cached_property
    def position(self) -> np.ndarray:
        """(3,) camera position in the world, LDU."""
        return _read_only(np.asarray(self.centre) + self.rotation[:, 2] * self.distance)

    @functools.cached_property
    def pose(self) -> np.ndarray:
        """4x4 camera-to-world transform (OpenGL: the camera looks along its -Z, +Y up); read-only."""
        pose = np.eye(4)
        pose[:3, :3] = self.rotation
        pose[:3, 3] = self.position
        return _read_only(pose)

    @functools.cached_property
    def view(self) -> np.ndarray:
        """4x4 world-to-camera transform (the inverse of pose); read-only."""
        rot = self.rotation
        view = np.eye(4)
        view[:3, :3] = rot.T
        view[:3, 3] = -rot.T @ self.position
        return _read_only(view)

    @property
    def aspect(self) -> float:
        """Width over height."""
        return self.width / self.height

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (vertical): a unit at depth z spans focal_px / z pixels."""
        return self.height / 2.0 / math.tan(self.fov / 2.0)

    @functools.cached_property
    def projection(self) -> np.ndarray:
        """4x4 OpenGL projection matrix (camera to clip space), as pyrender's PerspectiveCamera; read-only."""
        t = math.tan(self.fov / 2.0)
        n, f = self.near, self.far
        proj = np.zeros((4, 4))
        proj[0, 0] = 1.0 / (self.aspect * t)
        proj[1, 1] = 1.0 / t
        proj[2, 2] = (f + n) / (n - f)
        proj[2, 3] = 2.0 * f * n / (n - f)
        proj[3, 2] = -1.0
        return _read_only(proj)

    # ------------------------------------------------------------------ projection

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixels.

        Args:
            points: (N, 3) world positions, LDU (a single (3,) point is accepted too).

        Returns:
            (N, 2) float (row, col) pixel coordinates, (0, 0) being the centre of the top-left pixel
            and rows growing downward; and (N,) depth along the viewing axis (LDU, positive in front
            of the camera). Points at or behind the camera get meaningless pixel coordinates: check
            depth > near.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        view = self.view
        cam = pts @ view[:3, :3].T + view[:3, 3]
        depth = -cam[:, 2]
        focal = self.focal_px  # pixels per unit of x / depth, equal in x and y (square pixels)
        with np.errstate(divide="ignore", invalid="ignore"):
            col = (self.width - 1) / 2.0 + focal * cam[:, 0] / depth
            row = (self.height - 1) / 2.0 - focal * cam[:, 1] / depth
        return np.stack([row, col], axis=1), depth

    def axis_frame(self) -> np.ndarray:
        """3x3 world axes nearest the camera's right, up and backward directions, as columns (det +1).

        The axis-aligned rotation closest to the camera's rotation (largest trace of R^T C). Exact
        ties, such as the default camera's 135 deg azimuth where -X and -Z are equally "right", go to
        the earlier rotation in ORTHOGONAL_ROTATIONS, so the default camera gives right = -X, up = +Y,
        backward = -Z.
        """
        rot = self.rotation
        scores = np.einsum("kij,ij->k", ORTHOGONAL_ROTATIONS, rot)
        scores = np.round(scores, 9)  # float noise must not break exact ties
        return ORTHOGONAL_ROTATIONS[int(np.argmax(scores))].copy()
