"""kinetext.training."""
