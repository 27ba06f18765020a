"""The ChArUco calibration board: one definition to print, render and detect.

The simulator renders it on the bed (as a ``simulator.scene.TexturedQuad``), ``processing``
detects it with OpenCV's ``CharucoDetector`` for the hand-eye calibration, and a real rig prints
it (``board_image`` at 600 dpi on A4). If those sides used different boards, calibration would
measure the difference instead of the camera.

Frames:

* **board** — OpenCV's object frame of the board: origin at the outer corner of the top-left
  square of the drawn image, x along the image columns, y along the image rows (down the
  image), z = x cross y, *into* the board (away from a viewer looking at its printed face). The
  chessboard corners are at ``(i * square, j * square, 0)`` for inner indices ``i, j >= 1``.
* **quad** — the rendered rectangle (``simulator.scene.TexturedQuad``): origin at the centre of
  the printed sheet, x to the right and y up as the image is seen, z out of the printed face.
  ``T_quad_board`` maps board coordinates to quad coordinates.

Needs OpenCV (``cv2.aruco``), imported when a function needs it: ``formats`` itself only
depends on numpy, so the module imports without it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from formats.config import refuse_unknown_keys
from formats.errors import AuscultError
from formats.geometry import Matrix, make_transform

ARUCO_DICTIONARIES: Final = ("DICT_4X4_50", "DICT_4X4_100", "DICT_5X5_100", "DICT_6X6_250")
"""Dictionaries a board may use (each large enough for the default board's 17 markers)."""


@dataclass(frozen=True, kw_only=True)
class CharucoTarget:
    """A ChArUco board and the sheet it is printed on.

    Attributes
    ----------
    squares_x, squares_y : int
        Chessboard squares along the board's x (image columns) and y (image rows).
    square_m, marker_m : float
        Square edge and ArUco marker edge, metres (the marker sits in the white squares).
    dictionary : str
        OpenCV's predefined ArUco dictionary name (``cv2.aruco.<name>``).
    margin_m : float
        White border of the printed sheet around the board.
    legacy_pattern : bool
        OpenCV's pre-4.6 ChArUco layout (``CharucoBoard.setLegacyPattern``); it differs only
        for boards with an even number of rows.
    pixels_per_m : float
        Resolution of :meth:`sheet_image` (8 px per mm: a marker bit of 2.1 mm is 17 texels,
        sharp in any render down to the camera's ~0.3 mm footprint per pixel at 0.3 m).

    """

    squares_x: int = 5
    squares_y: int = 7
    square_m: float = 0.020
    marker_m: float = 0.015
    dictionary: str = "DICT_5X5_100"
    margin_m: float = 0.005
    legacy_pattern: bool = False
    pixels_per_m: float = 8000.0

    def __post_init__(self) -> None:
        if not (3 <= self.squares_x <= 30 and 3 <= self.squares_y <= 30):
            raise AuscultError(
                f"ChArUco board of {self.squares_x}x{self.squares_y} squares: each side needs "
                "3..30 squares"
            )
        if not (0.0 < self.marker_m < self.square_m <= 0.2):
            raise AuscultError(
                f"ChArUco marker {self.marker_m} m must be smaller than the square "
                f"{self.square_m} m (and the square at most 0.2 m)"
            )
        if self.dictionary not in ARUCO_DICTIONARIES:
            raise AuscultError(
                f"ArUco dictionary {self.dictionary!r} is not one of {ARUCO_DICTIONARIES}"
            )
        if not (0.0 <= self.margin_m <= 0.1 and 1000.0 <= self.pixels_per_m <= 50_000.0):
            raise AuscultError(
                f"sheet margin {self.margin_m} m must lie in 0..0.1 m and pixels_per_m "
                f"{self.pixels_per_m} in 1000..50000"
            )

    @property
    def board_size_m(self) -> tuple[float, float]:
        """Width (x) and height (y) of the chessboard area."""
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    @property
    def sheet_size_m(self) -> tuple[float, float]:
        """Width and height of the printed sheet (board plus margins)."""
        w, h = self.board_size_m
        return w + 2.0 * self.margin_m, h + 2.0 * self.margin_m

    @property
    def corner_count(self) -> int:
        """Number of inner chessboard corners (the ChArUco corners)."""
        return (self.squares_x - 1) * (self.squares_y - 1)

    @property
    def T_quad_board(self) -> Matrix:
        """Board object frame in the quad (sheet) frame (see the module docstring)."""
        w, h = self.sheet_size_m
        R = np.diag([1.0, -1.0, -1.0])
        return make_transform(R, [-w / 2.0 + self.margin_m, h / 2.0 - self.margin_m, 0.0])

    def corner_points(self) -> npt.NDArray[np.float64]:
        """Inner corners in the board frame, shape (corner_count, 3), in ChArUco id order."""
        i, j = np.meshgrid(
            np.arange(1, self.squares_x), np.arange(1, self.squares_y), indexing="xy"
        )
        xy = np.stack([i.ravel(), j.ravel()], axis=1) * self.square_m
        return np.hstack([xy, np.zeros((xy.shape[0], 1))])

    def cv_board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` of this target."""
        aruco = _aruco()
        dictionary = aruco.getPredefinedDictionary(getattr(aruco, self.dictionary))
        board = aruco.CharucoBoard(
            (self.squares_x, self.squares_y), self.square_m, self.marker_m, dictionary
        )
        board.setLegacyPattern(self.legacy_pattern)
        return board

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready description (the ``type`` key says ``charuco``)."""
        return {
            "type": "charuco",
            "squares_x": self.squares_x,
            "squares_y": self.squares_y,
            "square_m": self.square_m,
            "marker_m": self.marker_m,
            "dictionary": self.dictionary,
            "margin_m": self.margin_m,
            "legacy_pattern": self.legacy_pattern,
        }

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> CharucoTarget:
        """The target :meth:`as_dict` describes (unknown keys are refused by name)."""
        known = {"type", "squares_x", "squares_y", "square_m", "marker_m", "dictionary"}
        known |= {"margin_m", "legacy_pattern", "pixels_per_m"}
        refuse_unknown_keys(doc, known, where="the calibration target", error=AuscultError)
        if doc.get("type", "charuco") != "charuco":
            raise AuscultError(
                f"calibration target {doc!r} is not a ChArUco description; expected the keys "
                "of CharucoTarget.as_dict() with type 'charuco'"
            )
        try:
            return cls(**{k: v for k, v in doc.items() if k != "type"})
        except TypeError as err:
            raise AuscultError(f"calibration target {doc!r}: {err}") from err

    def sheet_image(self) -> npt.NDArray[np.uint8]:
        """The printed sheet as a BGR image (row 0 at the top), board centred in its margin."""
        cv2 = _cv2()
        w, h = self.board_size_m
        bw, bh = round(w * self.pixels_per_m), round(h * self.pixels_per_m)
        board = self.cv_board().generateImage((bw, bh), marginSize=0, borderBits=1)
        m = round(self.margin_m * self.pixels_per_m)
        sheet = np.full((bh + 2 * m, bw + 2 * m), 255, dtype=np.uint8)
        sheet[m : m + bh, m : m + bw] = board
        return np.asarray(cv2.cvtColor(sheet, cv2.COLOR_GRAY2BGR), dtype=np.uint8)


DEFAULT_TARGET: Final = CharucoTarget()
"""The project's board: 5 x 7 squares of 20 mm with 15 mm DICT_5X5_100 markers and a 5 mm
margin, a 110 x 150 mm plate that fits on the bed beside the patient's flank (the virtual rig
puts it there). At 0.30-0.36 m a square spans about 50-60 colour pixels (1280x720), and its
24 corners are located to about 0.1 px."""


def _cv2() -> Any:
    try:
        import cv2  # noqa: PLC0415 - optional for the formats package
    except ImportError as err:  # pragma: no cover - cv2 is a project dependency
        raise AuscultError(
            "the ChArUco board needs OpenCV: pip install opencv-python-headless"
        ) from err
    return cv2


def _aruco() -> Any:
    return _cv2().aruco
