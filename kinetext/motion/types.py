"""The motion object that crosses module boundaries: global joint positions in mm, y-up, at a stated fps."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kinetext.skeleton import NUM_JOINTS


class MotionFormatError(ValueError):
    """A motion file could not be read; the message names the file and the place."""


MAX_POSITION_MM = 1e7  # 10 km from the origin: no capture volume is that large (BVH channels of 1e30 were read)


def check_extent(positions: np.ndarray, path: object) -> None:
    """Refuse joint positions (mm) farther than MAX_POSITION_MM from the origin, naming the first such frame."""
    far = np.abs(positions) > MAX_POSITION_MM
    if far.any():
        k = int(np.argwhere(far)[0, 0])
        raise MotionFormatError(
            f"{path}: frame {k}: joint positions beyond {MAX_POSITION_MM:g} mm (10 km): not a human motion"
            " (wrong units?)"
        )


@dataclass
class Motion:
    positions: np.ndarray  # (frames, 21, 3) float32, mm, y-up
    fps: float
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float32)
        if self.positions.ndim != 3 or self.positions.shape[1:] != (NUM_JOINTS, 3):
            raise ValueError(
                f"motion {self.name!r}: positions must be (frames, {NUM_JOINTS}, 3), got {self.positions.shape}"
            )
        if not self.fps > 0:
            raise ValueError(f"motion {self.name!r}: fps must be positive, got {self.fps}")

    @property
    def frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def seconds(self) -> float:
        return self.frames / self.fps
