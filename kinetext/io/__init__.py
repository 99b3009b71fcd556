"""Files in and out: BVH, KIT-ML MMM XML, HumanML3D folders."""

from kinetext.io.motion import Motion, MotionFormatError

__all__ = ["Motion", "MotionFormatError"]
