"""kinetext.data."""
