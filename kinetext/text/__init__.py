"""kinetext.text."""
