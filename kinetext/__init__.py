"""kinetext: English sentences to 3D human animations (Ghosh et al., ICCV 2021, and beyond)."""

__version__ = "0.1.0"
