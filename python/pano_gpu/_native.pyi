"""Type stubs of pano_gpu's native module (see the docstrings at run time)."""

from os import PathLike
from typing import Iterator, Optional, Union, overload

import numpy as np
import numpy.typing as npt

_Path = Union[str, PathLike[str]]
_Rgb = Union[npt.NDArray[np.uint8], npt.NDArray[np.uint16], npt.NDArray[np.float32]]
_Map = Union[npt.NDArray[np.float32], npt.NDArray[np.float64]]
_Adapter = Union[str, int, None]

class PanoGpuError(Exception):
    """A failure that is not the caller's input: the GPU, the weights, a file."""

class Depth:
    """SliceNet: an RGB panorama to dense depth in metres."""

    def __init__(self, weights: _Path, *, adapter: _Adapter = None, tier: Optional[str] = None) -> None: ...
    @overload
    def predict(self, rgb: _Rgb) -> npt.NDArray[np.float32]: ...
    @overload
    def predict(self, rgb: list[_Rgb]) -> list[npt.NDArray[np.float32]]: ...
    @property
    def size(self) -> tuple[int, int]: ...

class Complete:
    """DPC: an RGB panorama and optional sparse depth to dense depth in metres."""

    def __init__(self, weights: _Path, *, adapter: _Adapter = None, tier: Optional[str] = None) -> None: ...
    def predict(
        self,
        rgb: _Rgb,
        sparse: Optional[_Map] = None,
        anchor: bool = True,
        max_range: float = 100.0,
    ) -> npt.NDArray[np.float32]: ...
    @property
    def size(self) -> tuple[int, int]: ...

class Mesh:
    """A closed room mesh, metres, camera at the origin, Z up."""

    @property
    def vertices(self) -> npt.NDArray[np.float32]: ...
    @property
    def faces(self) -> npt.NDArray[np.int32]: ...
    def save(self, path: _Path, *, axes: str = "network", overwrite: bool = False) -> None: ...
    def __iter__(self) -> Iterator[npt.NDArray[np.generic]]: ...
    def __len__(self) -> int: ...

class Layout:
    """Deep3DLayout: an RGB panorama to a closed room mesh."""

    def __init__(
        self,
        weights: _Path,
        *,
        depth_weights: Optional[_Path] = None,
        adapter: _Adapter = None,
        tier: Optional[str] = None,
    ) -> None: ...
    def predict(self, rgb: _Rgb, depth: Optional[_Map] = None, max_range: float = 100.0) -> Mesh: ...
    @property
    def size(self) -> tuple[int, int]: ...

def read_image(path: _Path) -> Union[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]: ...
def read_depth(path: _Path, *, unit: str = "mm") -> npt.NDArray[np.float32]: ...
def write_depth(path: _Path, depth: _Map, *, unit: str = "mm", overwrite: bool = False) -> None: ...
def simulate_lidar(
    depth: _Map,
    *,
    beams: int = 16,
    vfov: float = 30.0,
    step: float = 0.2,
    yaw: float = 0.0,
    pitch: float = 0.0,
    roll: float = 0.0,
    noise: float = 0.0,
    range: float = 100.0,
    x: float = 0.0,
    y: float = 0.0,
    z: float = 0.0,
    seed: int = 0,
    max_range: float = 100.0,
) -> npt.NDArray[np.float32]: ...
def eval_depth(
    pred: _Map,
    gt: _Map,
    *,
    protocol: str = "standard",
    max_depth: Optional[float] = None,
    max_range: float = 100.0,
    mask: Optional[npt.NDArray[np.bool_]] = None,
) -> dict[str, float]: ...
def convert(checkpoint: _Path, output: _Path, *, half: bool = False, overwrite: bool = False) -> dict[str, object]: ...
def info(*, adapter: _Adapter = None, tier: Optional[str] = None) -> str: ...
