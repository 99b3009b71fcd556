"""kinetext.models."""
