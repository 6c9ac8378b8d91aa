"""What the Make3D data set ("Dataset-1", Saxena, Sun & Ng, PAMI 2009) is, as constants.

Every module that needs a fact of the data set's format imports it from here: file names, the
depth grid, the camera, the laser's range and the archives' folders. Sources: the data set's
documentation on make3d.cs.cornell.edu, the public Make3D MATLAB code (``LearningCode``), and
public evaluation code that reads the archives (FCRN-DepthPrediction ``evaluateMake3D.m``,
monodepth-style Make3D loaders).
"""

from __future__ import annotations

import re

__all__ = [
    "CAMERA_INTRINSICS",
    "DEPTH_CHANNEL",
    "DEPTH_PREFIX",
    "DEPTH_RE",
    "GRID_CHANNELS",
    "GRID_SHAPE",
    "GRID_VARIABLE",
    "IMAGE_PREFIX",
    "IMAGE_RE",
    "IMAGE_SIZE",
    "LASER_MAX_M",
    "SETS",
    "SET_FOLDERS",
    "TEST134",
    "TRAIN400",
    "MakeSet",
]

#: Largest depth the laser scanner returns, metres. Cells beyond it (and the sky, which the
#: archives store at this value) are at the laser maximum; depths above it are invalid.
#: The Make3D code and every public Make3D evaluation clip at this value.
LASER_MAX_M = 81.9

#: Depth grid of ``Position3DGrid``: rows down the image, columns across.
GRID_SHAPE: tuple[int, int] = (55, 305)
#: Image size (H, W) in pixels: portrait 1704 wide x 2272 tall.
IMAGE_SIZE: tuple[int, int] = (2272, 1704)
#: Camera (fx, fy, cx, cy) in pixels of the full-size image, from the Make3D code.
CAMERA_INTRINSICS: tuple[float, float, float, float] = (2400.21, 2407.33, 833.72, 1110.71)

#: MATLAB variable of the depth files and its channel of Euclidean depth (0-based): the channels
#: are vertical Y, horizontal X, projective depth Z and Euclidean depth d, in metres.
GRID_VARIABLE = "Position3DGrid"
DEPTH_CHANNEL = 3
#: Channels of ``Position3DGrid``, its last axis: the grid is (rows, columns, 4).
GRID_CHANNELS = 4

IMAGE_PREFIX = "img-"
DEPTH_PREFIX = "depth_sph_corr-"
IMAGE_RE = re.compile(r"^img-(?P<stem>.+)\.(?:jpe?g|png)$", re.IGNORECASE)
DEPTH_RE = re.compile(r"^depth_sph_corr-(?P<stem>.+)\.mat$", re.IGNORECASE)


class MakeSet:
    """One of Make3D's two image sets and the folders its archives unpack to.

    Attributes
    ----------
    name : str
        ``"train400"`` or ``"test134"``.
    size : int
        Pairs the set has.
    image_dir, depth_dir : str
        Folder of the images and of the depth files once the archives are unpacked.
    """

    def __init__(self, name: str, size: int, image_dir: str, depth_dir: str) -> None:
        self.name, self.size, self.image_dir, self.depth_dir = name, size, image_dir, depth_dir

    def __repr__(self) -> str:
        return f"MakeSet({self.name!r}, {self.size})"


#: The papers' 400 training images (Train400Img.tar.gz is flat: it is unpacked into this folder).
TRAIN400 = MakeSet("train400", 400, "Train400Img", "Train400Depth")
#: The 134 test images every later Make3D paper evaluates on (Test134Depth.tar.gz holds
#: ``Gridlaserdata/``).
TEST134 = MakeSet("test134", 134, "Test134", "Gridlaserdata")
SETS: dict[str, MakeSet] = {s.name: s for s in (TRAIN400, TEST134)}
#: Folder name (lower case) -> set name, for files found under these folders.
SET_FOLDERS: dict[str, str] = {
    folder.lower(): s.name for s in SETS.values() for folder in (s.image_dir, s.depth_dir)
} | {"test134depth": "test134"}
