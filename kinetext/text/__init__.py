"""kinetext.text: sentences -> per-word feature vectors (BERT layers or GloVe) and their on-disk cache."""

from kinetext.text.cache import FeatureCache
from kinetext.text.encoders import (
    DEFAULT_ENCODER,
    BertLayerEncoder,
    EncoderSpec,
    GloveEncoder,
    TextEncoder,
    make_encoder,
)
from kinetext.text.words import split_words

__all__ = [
    "DEFAULT_ENCODER",
    "BertLayerEncoder",
    "EncoderSpec",
    "FeatureCache",
    "GloveEncoder",
    "TextEncoder",
    "make_encoder",
    "split_words",
]
