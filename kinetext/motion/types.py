"""The motion object that crosses module boundaries: global joint positions in mm, y-up, at a stated fps."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kinetext.skeleton import NUM_JOINTS


class MotionFormatError(ValueError):
    """A motion file could not be read; the message names the file and the place."""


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
