"""kinetext.evaluation."""
