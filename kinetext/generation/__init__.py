"""kinetext.generation."""
