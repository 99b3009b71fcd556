"""kinetext.data.corpus."""
