"""Stewart-platform geometry, presets and the 42-parameter error layout.

Conventions (docs/formats.md): lengths in mm. Platform joints ``p_i`` are in the
platform frame, base joints ``b_i`` in the base frame. The commanded (encoder)
leg length of a model is ``l_i = |t + R p_i - b_i| - length_offset_i``.

The 42 error parameters, leg by leg: ``dp{i}x, dp{i}y, dp{i}z, dl{i}, db{i}x,
db{i}y, db{i}z`` (mm). Applying a parameter vector to a nominal geometry adds
``dp_i`` to the platform joint, ``db_i`` to the base joint and ``dl_i`` to the
length offset.

The 48-parameter model adds per leg a scale error ``ds{i}`` (dimensionless,
after ``db{i}z`` in each leg's block), for screw-pitch or spool errors: the
commanded length becomes ``l_i = (|L_i| - offset_i) / s_i`` with
``s_i = length_scale_i (1 + ds_i)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinematics.errors import InputError, unknown_fields
from kinematics.parameters import KINEMATIC_COLUMNS, N_LEGS, ParameterLayout
from kinematics.payload import Payload

PARAMS_PER_LEG = len(KINEMATIC_COLUMNS)
N_PARAMS = ParameterLayout().n_params
PARAMETER_NAMES: tuple[str, ...] = ParameterLayout().names
PARAMETER_NAMES_48: tuple[str, ...] = ParameterLayout(scale_factors=True).names


def parameter_names(n_params: int) -> tuple[str, ...]:
    """Names of the layout with ``n_params`` parameters (42 or 48)."""
    return ParameterLayout.of_size(n_params).names


# No Stewart platform is larger: a joint, a leg or a workspace beyond 100 m is a unit mistake or a typo, and
# the kinematics of such numbers overflow (checked where the documents are parsed, quoting what was sent).
PHYSICAL_SIZE_MM = 1e5


def _physical(arr: np.ndarray, field_name: str, limit: float = PHYSICAL_SIZE_MM, unit: str = "mm") -> np.ndarray:
    """``arr`` if every |value| is at most ``limit``; else InputError naming the field and quoting the value."""
    big = np.abs(arr) > limit
    if np.any(big):
        where = np.argwhere(big)[0] if arr.ndim else ()
        index = "".join(f"[{int(i)}]" for i in where)
        raise InputError(
            f"{field_name}{index}",
            f"{float(arr[tuple(where)]):.6g} {unit} is beyond the {limit:g} {unit} of any actuator of this kind "
            "(mm and deg expected)",
        )
    return arr


def _as_array(value: Any, shape: tuple[int, ...], field_name: str, unit: str) -> np.ndarray:
    """Convert ``value`` to a finite float array of ``shape`` or raise InputError."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(field_name, f"expected numbers of shape {list(shape)} in {unit}") from None
    if arr.shape != shape:
        raise InputError(field_name, f"expected shape {list(shape)} in {unit}, got {list(arr.shape)}")
    if not np.all(np.isfinite(arr)):
        raise InputError(field_name, f"values must be finite numbers in {unit} (found NaN or inf)")
    return arr


@dataclass(frozen=True)
class Workspace:
    """Box of poses about home: ``home +- half_range`` (mm for xyz, deg for angles)."""

    half_range_mm: tuple[float, float, float]
    half_range_deg: tuple[float, float, float]

    def bounds(self, home_pose: np.ndarray, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper (6,) pose bounds (mm, rad) of the box scaled by ``scale``."""
        half = np.concatenate([self.half_range_mm, np.deg2rad(self.half_range_deg)]) * scale
        return home_pose - half, home_pose + half

    @property
    def half_range(self) -> np.ndarray:
        """(6,) half ranges [mm, mm, mm, rad, rad, rad]."""
        return np.concatenate([self.half_range_mm, np.deg2rad(self.half_range_deg)])

    def to_dict(self) -> dict[str, list[float]]:
        """JSON form: half ranges about home, ``{"position_mm": [3], "orientation_deg": [3]}``."""
        return {"position_mm": list(self.half_range_mm), "orientation_deg": list(self.half_range_deg)}

    @classmethod
    def from_dict(cls, doc: Any, field_name: str = "workspace") -> Workspace:
        """Parse ``{"position_mm": [3], "orientation_deg": [3]}`` (positive half ranges about home)."""
        if not isinstance(doc, dict) or set(doc) != {"position_mm", "orientation_deg"}:
            raise InputError(field_name, "expected {position_mm: [3] mm, orientation_deg: [3] deg} half ranges")
        mm = _physical(
            _as_array(doc["position_mm"], (3,), f"{field_name}.position_mm", "mm"), f"{field_name}.position_mm"
        )
        deg = _as_array(doc["orientation_deg"], (3,), f"{field_name}.orientation_deg", "deg")
        if np.any(mm <= 0) or np.any(deg <= 0) or np.any(deg > 90):
            raise InputError(field_name, "half ranges must be positive (mm) and in (0, 90] deg")
        return cls(tuple(map(float, mm)), tuple(map(float, deg)))


def _check_joint_layout(joints: np.ndarray, field_name: str) -> None:
    """Refuse coincident joints and joints all on one line: no platform moves on those."""
    size = max(float(np.max(np.linalg.norm(joints - joints.mean(axis=0), axis=1))), 1e-300)
    distances = np.linalg.norm(joints[:, None] - joints[None], axis=-1) + np.eye(N_LEGS) * size
    if distances.min() < 1e-6 * size:
        i, j = np.unravel_index(np.argmin(distances), distances.shape)
        raise InputError(f"{field_name}[{max(i, j)}]", f"coincides with {field_name}[{min(i, j)}] (mm)")
    spread = np.linalg.svd(joints - joints.mean(axis=0), compute_uv=False)
    if spread[1] < 1e-6 * spread[0]:
        raise InputError(field_name, "all six joints lie on one line: not a Stewart platform (mm)")


def _stroke(value: Any) -> np.ndarray:
    """(6, 2) [min, max] commanded leg lengths (mm) from [min, max] or one pair per leg."""
    arr = np.asarray(value, dtype=float)
    if arr.shape == (2,):
        arr = np.tile(arr, (N_LEGS, 1))
    arr = _physical(_as_array(arr, (N_LEGS, 2), "stroke_mm", "mm"), "stroke_mm")
    if np.any(arr[:, 0] <= 0) or np.any(arr[:, 1] <= arr[:, 0]):
        raise InputError("stroke_mm", "each leg's [min, max] must satisfy 0 < min < max (mm)")
    return arr


@dataclass(frozen=True)
class Geometry:
    """A nominal or calibrated Stewart-platform model.

    Attributes:
        platform_joints: (6, 3) joint positions in the platform frame, mm.
        base_joints: (6, 3) joint positions in the base frame, mm.
        length_offsets: (6,) ``|L_i| - s_i * commanded length``, mm.
        home_height: z of the platform origin at home, mm.
        length_scales: (6,) ``s_i``, mm of leg per mm commanded (1 unless
            calibrated with the 48-parameter model).
        stroke_mm: (6, 2) [min, max] commanded leg length per leg (mm), or None (not declared).
        workspace: the box of poses the actuator may be commanded to, or None (not declared).
        payload: the mass the platform carries (:class:`kinematics.payload.Payload`), or None (not declared).
    """

    platform_joints: np.ndarray
    base_joints: np.ndarray
    length_offsets: np.ndarray = field(default_factory=lambda: np.zeros(N_LEGS))
    home_height: float = 0.0
    length_scales: np.ndarray = field(default_factory=lambda: np.ones(N_LEGS))
    stroke_mm: np.ndarray | None = None
    workspace: Workspace | None = None
    payload: Payload | None = None

    def __post_init__(self) -> None:
        for name, shape in (("platform_joints", (N_LEGS, 3)), ("base_joints", (N_LEGS, 3)), ("length_offsets", (6,))):
            object.__setattr__(self, name, _physical(_as_array(getattr(self, name), shape, name, "mm"), name))
        h = _physical(_as_array(self.home_height, (), "home_height", "mm"), "home_height")
        object.__setattr__(self, "home_height", float(h))
        scales = _as_array(self.length_scales, (N_LEGS,), "length_scales", "mm/mm")
        if np.any(scales <= 0.5) or np.any(scales >= 2.0):
            raise InputError("length_scales", "must lie in (0.5, 2) (mm of leg per mm commanded)")
        object.__setattr__(self, "length_scales", scales)
        for name in ("platform_joints", "base_joints"):
            _check_joint_layout(getattr(self, name), name)
        if self.stroke_mm is not None:
            object.__setattr__(self, "stroke_mm", _stroke(self.stroke_mm))
            self.stroke_mm.setflags(write=False)
        for arr in (self.platform_joints, self.base_joints, self.length_offsets, self.length_scales):
            arr.setflags(write=False)

    @property
    def home_pose(self) -> np.ndarray:
        """(6,) home pose [0, 0, home_height, 0, 0, 0] (mm, rad)."""
        return np.array([0.0, 0.0, self.home_height, 0.0, 0.0, 0.0])

    def to_dict(self) -> dict[str, Any]:
        """The Geometry document (docs/formats.md) (mm); ``length_scales`` only when not all 1."""
        doc: dict[str, Any] = {
            "platform_joints": self.platform_joints.tolist(),
            "base_joints": self.base_joints.tolist(),
            "length_offsets": self.length_offsets.tolist(),
            "home_height": self.home_height,
        }
        if np.any(self.length_scales != 1.0):
            doc["length_scales"] = self.length_scales.tolist()
        if self.stroke_mm is not None:
            same = np.all(self.stroke_mm == self.stroke_mm[0])
            doc["stroke_mm"] = self.stroke_mm[0].tolist() if same else self.stroke_mm.tolist()
        if self.workspace is not None:
            doc["workspace"] = self.workspace.to_dict()
        if self.payload is not None:
            doc["payload"] = self.payload.to_dict()
        return doc

    @classmethod
    def from_dict(cls, doc: Any, field_name: str = "geometry") -> Geometry:
        """Parse a Geometry document, ``{"preset": name}`` or a preset name string.

        Raises:
            InputError: naming the field on a wrong shape, non-finite value,
                unknown key or unknown preset.
        """
        if isinstance(doc, str):
            return get_preset(doc, field_name).geometry
        if not isinstance(doc, dict):
            raise InputError(field_name, "expected a Geometry object or a preset name")
        if "preset" in doc:
            extra = set(doc) - {"preset"}
            if extra:
                raise InputError(field_name, f"unknown fields beside 'preset': {sorted(extra)}")
            return get_preset(doc["preset"], f"{field_name}.preset").geometry
        allowed = {
            "platform_joints",
            "base_joints",
            "length_offsets",
            "home_height",
            "length_scales",
            "stroke_mm",
            "workspace",
            "payload",
        }
        extra = set(doc) - allowed
        if extra:
            raise InputError(field_name, unknown_fields(extra, allowed))
        for key in ("platform_joints", "base_joints"):
            if key not in doc:
                raise InputError(f"{field_name}.{key}", "required field is missing (mm)")
        try:
            return cls(
                platform_joints=doc["platform_joints"],
                base_joints=doc["base_joints"],
                length_offsets=_default(doc.get("length_offsets"), np.zeros(N_LEGS)),
                home_height=_default(doc.get("home_height"), 0.0),
                length_scales=_default(doc.get("length_scales"), np.ones(N_LEGS)),
                stroke_mm=doc.get("stroke_mm"),
                workspace=None if doc.get("workspace") is None else Workspace.from_dict(doc["workspace"], "workspace"),
                payload=None if doc.get("payload") is None else Payload.from_dict(doc["payload"]),
            )
        except InputError as exc:
            raise InputError(f"{field_name}.{exc.field}", exc.message) from None

    def with_parameters(self, theta: np.ndarray) -> Geometry:
        """The geometry with the 42 (or 48) error parameters applied.

        Args:
            theta: (42,) parameters (docs/formats.md order), mm; or (48,) with ``ds{i}`` last in each leg block.

        Returns:
            A new Geometry: ``p_i + dp_i``, ``b_i + db_i``, ``offset_i + dl_i`` (and ``s_i (1 + ds_i)``).
        """
        blocks = parameters_to_blocks(theta)
        scales = self.length_scales * (1.0 + blocks[:, 7]) if blocks.shape[1] == 8 else self.length_scales
        return Geometry(
            platform_joints=self.platform_joints + blocks[:, 0:3],
            base_joints=self.base_joints + blocks[:, 4:7],
            length_offsets=self.length_offsets + blocks[:, 3],
            home_height=self.home_height,
            length_scales=scales,
            stroke_mm=self.stroke_mm,
            workspace=self.workspace,
            payload=self.payload,
        )

    def parameters_relative_to(self, nominal: Geometry) -> np.ndarray:
        """(42,) parameter vector that maps ``nominal`` to this geometry, mm."""
        blocks = np.empty((N_LEGS, PARAMS_PER_LEG))
        blocks[:, 0:3] = self.platform_joints - nominal.platform_joints
        blocks[:, 3] = self.length_offsets - nominal.length_offsets
        blocks[:, 4:7] = self.base_joints - nominal.base_joints
        return blocks.reshape(N_PARAMS)


def same_geometry(a: Geometry, b: Geometry) -> bool:
    """Whether two geometries describe the same nominal actuator (joints, offsets, scales, limits)."""

    def close(x, y) -> bool:
        if x is None or y is None:
            return x is None and y is None
        return bool(np.allclose(x, y, rtol=0, atol=1e-9))

    same_workspace = (a.workspace is None) == (b.workspace is None) and (
        a.workspace is None or close(a.workspace.half_range, b.workspace.half_range)
    )
    return (
        close(a.platform_joints, b.platform_joints)
        and close(a.base_joints, b.base_joints)
        and close(a.length_offsets, b.length_offsets)
        and close(a.length_scales, b.length_scales)
        and close(a.home_height, b.home_height)
        and close(a.stroke_mm, b.stroke_mm)
        and same_workspace
    )


def _default(value: Any, default: Any) -> Any:
    # an optional field given as null means its default
    return default if value is None else value


def parameters_to_blocks(theta: np.ndarray) -> np.ndarray:
    """Reshape (42,) or (48,) parameters into (6, 7) or (6, 8) per-leg blocks [dp (3), dl, db (3)(, ds)]."""
    theta = np.asarray(theta, dtype=float)
    return ParameterLayout.of_size(theta.size).blocks(theta)


@dataclass(frozen=True)
class Preset:
    """A named nominal geometry with its workspace and a description."""

    name: str
    geometry: Geometry
    workspace: Workspace
    description: str


def _paper_preset() -> Preset:
    # Table 1 of Kazezkhan et al. 2025: all joints at z = 0, h = 564.124 mm; Table 2 workspace.
    platform = [
        [242.6900, -60.0000, 0.0],
        [242.6900, 60.0000, 0.0],
        [-69.3850, 240.0000, 0.0],
        [-173.3080, 180.1790, 0.0],
        [-173.3080, -180.1790, 0.0],
        [-69.3850, -240.0000, 0.0],
    ]
    base = [
        [312.2660, -390.5000, 0.0],
        [312.2660, 390.5000, 0.0],
        [182.0500, 465.6800, 0.0],
        [-494.3160, 75.1800, 0.0],
        [-494.3160, -75.1800, 0.0],
        [182.0500, -465.6800, 0.0],
    ]
    workspace = Workspace((50.0, 50.0, 50.0), (5.0, 5.0, 5.0))
    return Preset(
        name="paper",
        geometry=Geometry(platform, base, np.zeros(N_LEGS), 564.124, workspace=workspace),
        workspace=workspace,
        description="Kazezkhan et al. 2025, Table 1 geometry and Table 2 workspace (+-50 mm, +-5 deg about home)",
    )


def _ring(radius: float, angles_deg: list[float], z: float) -> np.ndarray:
    a = np.deg2rad(angles_deg)
    return np.c_[radius * np.cos(a), radius * np.sin(a), np.full(N_LEGS, z)]


def _large_stroke_preset() -> Preset:
    # A generic large-stroke hexapod: base joints on a 410 mm circle, platform joints on 219 mm
    # (40 mm below the platform frame), legs 650-920 mm; reaches +-330 mm in x and y and
    # +-15 deg, though not all at once: poses are drawn in the box and kept inside the stroke.
    base = _ring(410.0, [-8.0, 8.0, 112.0, 128.0, 232.0, 248.0], 0.0)
    platform = _ring(219.0, [-45.0, 45.0, 75.0, 165.0, 195.0, 285.0], -40.0)
    workspace = Workspace((330.0, 330.0, 100.0), (15.0, 15.0, 15.0))
    geometry = Geometry(platform, base, np.zeros(N_LEGS), 740.0, stroke_mm=[650.0, 920.0], workspace=workspace)
    return Preset(
        name="large-stroke",
        geometry=geometry,
        workspace=workspace,
        description="generic large-stroke hexapod: base radius 410 mm, platform 219 mm, legs 650-920 mm, "
        "+-330 mm and +-15 deg (not all at once)",
    )


PRESETS: dict[str, Preset] = {p.name: p for p in (_paper_preset(), _large_stroke_preset())}


def get_preset(name: Any, field_name: str = "preset") -> Preset:
    """Look up a preset by name.

    Raises:
        InputError: for an unknown name, listing the known ones.
    """
    if not isinstance(name, str) or name not in PRESETS:
        raise InputError(field_name, f"unknown preset {name!r}; known: {sorted(PRESETS)}")
    return PRESETS[name]


def workspace_for(geometry: Geometry) -> Workspace:
    """The workspace a geometry declares; else its preset's; else one derived from its size.

    The derived box (a tenth of the mean home leg length in position, 5 deg in angle)
    only serves figures and designs of geometries that declare nothing.
    """
    if geometry.workspace is not None:
        return geometry.workspace
    for preset in PRESETS.values():
        if math.isclose(preset.geometry.home_height, geometry.home_height) and np.allclose(
            preset.geometry.platform_joints, geometry.platform_joints, atol=20.0
        ):
            return preset.workspace
    # the legs' length at home (identity rotation), without importing the kinematics built on this module
    home_legs = geometry.platform_joints + geometry.home_pose[:3] - geometry.base_joints
    size = 0.1 * float(np.mean(np.linalg.norm(home_legs, axis=1)))
    return Workspace((size, size, size), (5.0, 5.0, 5.0))
