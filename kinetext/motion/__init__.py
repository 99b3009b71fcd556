"""kinetext.motion."""
