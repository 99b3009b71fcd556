"""kinetext.render."""
