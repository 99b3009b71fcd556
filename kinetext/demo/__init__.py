"""kinetext.demo."""
