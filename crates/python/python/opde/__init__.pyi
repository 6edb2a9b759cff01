"""Type stubs of opde's extension module (opde._opde)."""

from os import PathLike
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike]
_Array = npt.NDArray[Union[np.float32, np.float64]]

class OpdeError(ValueError):
    """An input opde refuses, with opde's one-line message."""

class Scene:
    """A checked, indexed scene (mm, camera frame): predict many times against it."""

    def __init__(self, points: _Array, normals: Optional[_Array] = None) -> None: ...
    @staticmethod
    def read(
        path: _Path,
        intrinsics: Optional[Union[_Path, dict[str, Any]]] = None,
        depth_scale: Optional[float] = None,
    ) -> "Scene":
        """Any cloud file straight into a scene (no numpy arrays on the way)."""
    def __len__(self) -> int: ...
    @property
    def dropped(self) -> int:
        """Points dropped on the way in (a NaN or infinite coordinate)."""
    @property
    def bad_normals(self) -> int:
        """Normals that were zero or not finite (all are then re-estimated)."""

class Result:
    """One initial pose's distribution and decision."""

    @property
    def probabilities(self) -> Optional[npt.NDArray[np.float32]]:
        """(2, revolutions): index [reflection, revolution degree]; None without a distribution."""
    @property
    def reflection_mass(self) -> Optional[npt.NDArray[np.float32]]:
        """(2,): each reflection half's mass."""
    @property
    def best_window(self) -> Optional[Tuple[int, float, float, float]]:
        """(reflection, start degree, width degrees, mass) of the best window."""
    @property
    def cam_from_obj(self) -> Optional[npt.NDArray[np.float32]]:
        """(4, 4): the most likely pose."""
    @property
    def cam_from_obj_init(self) -> npt.NDArray[np.float32]:
        """(4, 4): the initial pose as given."""
    @property
    def points_in_crop(self) -> Optional[int]: ...
    @property
    def action(self) -> Optional[str]:
        """"act" (certain) or "reorient"; None when no_decision is set."""
    @property
    def reason(self) -> Optional[str]:
        """Why an uncertain pose is not acted on."""
    @property
    def no_decision(self) -> Optional[str]:
        """Why there is no distribution (too few points, the refinement refused the pose)."""
    def decision(
        self, policy: str, window_deg: float = 15.0, tau: Optional[float] = None
    ) -> Tuple[Optional[str], Optional[str]]:
        """(action, reason) of the same distribution under another rule."""

class Model:
    """A model folder, loaded once."""

    def __init__(self, path: _Path, device: str = "cpu") -> None: ...
    @property
    def name(self) -> str: ...
    @property
    def obj_id(self) -> Optional[int]: ...
    @property
    def revolutions(self) -> int: ...
    def describe_rules(
        self, rules: Sequence[str] = ("reflection", "pose"), window_deg: float = 15.0
    ) -> list[str]: ...
    def predict(
        self,
        scene: Union[Scene, _Array],
        poses: _Array,
        normals: Optional[_Array] = None,
        seed: int = 0,
        policy: str = "pose",
        window_deg: float = 15.0,
        tau: Optional[float] = None,
    ) -> list[Result]:
        """Every initial pose (K, 4, 4) against one scene; never raises for a pose opde cannot
        judge (its result has no_decision set)."""
    def evaluate(
        self,
        data: _Path,
        split: str = "test",
        limit: Optional[int] = None,
        seed: int = 1,
        pose_noise: Tuple[float, float, float] = (1.0, 3.0, 0.5),
        tau: Optional[float] = None,
        also: Sequence[str] = (),
    ) -> dict[str, Any]:
        """Coverage and precision on a BOP split: {"cases", "rows", "markdown"}."""

def read_cloud(
    path: _Path,
    intrinsics: Optional[Union[_Path, dict[str, Any]]] = None,
    depth_scale: Optional[float] = None,
) -> Tuple[npt.NDArray[np.float32], Optional[npt.NDArray[np.float32]]]:
    """(points, normals) of any cloud opde reads: PLY, PCD, NPY, or a depth PNG with intrinsics."""

def calibrate(
    model: _Path,
    data: _Path,
    rules: Sequence[str] = ("reflection", "pose"),
    target: float = 0.99,
    split: str = "val",
    cal_split: str = "cal",
    limit: Optional[int] = None,
    seed: int = 1,
    dry_run: bool = False,
) -> dict[str, Any]:
    """Temperatures on split, thresholds certified on cal_split, written into model.json unless
    dry_run: {"written", "certification", "warnings"}."""
