"""A text–motion evaluator in the manner of Guo et al. (2022), and the metrics later papers report with it.

Two encoders map a sentence (cached word features, GloVe by default: independent of the models' BERT features)
and a motion (the 64-channel representation of its global positions, z-normalised with the evaluator's own
training statistics) into one embedding space. They are trained contrastively (symmetric InfoNCE over cosine
similarities, pairs that share a sentence masked out of each other's negatives) on the store's training split
only, and saved as their own safetensors checkpoint. Embeddings are L2-normalised; distances are Euclidean.

From the embeddings: FID, R-precision top-1/2/3 (batches of 32), MM-Dist, Diversity and MultiModality, each a
mean with a 95 % confidence interval (1.96 std / sqrt(R)) over R repeated draws; and compositional scores, each
segment of a sequential composition against its own sub-sentence. The literature's evaluator weights are not
available offline, so these numbers compare models evaluated with the same evaluator checkpoint here, never
with published tables. Written by hand where no library computes these (FID uses scipy.linalg.sqrtm).

The package, one concept a module: `model` (the encoders and their config), `checkpoint` (the file format),
`training` (pairs, loss, loop), `scores` (the metrics on embeddings). Everything public is importable from here.
"""

from kinetext.evaluation.evaluator.checkpoint import EVALUATOR_FORMAT, EVALUATOR_KIND, load_evaluator, save_evaluator
from kinetext.evaluation.evaluator.model import MIN_MOTION_FRAMES, EvaluatorConfig, TextMotionEvaluator
from kinetext.evaluation.evaluator.scores import (
    COMPOSITIONAL_COLUMNS,
    MODERN_COLUMNS,
    NOT_COMPARABLE,
    R_PRECISION_BATCH,
    Segment,
    compositional_scores,
    diversity,
    estimate,
    fid,
    modern_metrics,
    multimodality,
    r_precision,
)
from kinetext.evaluation.evaluator.training import TrainingPair, store_pairs, train_evaluator, train_from_store

__all__ = [
    "COMPOSITIONAL_COLUMNS", "EVALUATOR_FORMAT", "EVALUATOR_KIND", "MIN_MOTION_FRAMES", "MODERN_COLUMNS",
    "NOT_COMPARABLE", "R_PRECISION_BATCH", "EvaluatorConfig", "Segment", "TextMotionEvaluator", "TrainingPair",
    "compositional_scores", "diversity", "fid", "load_evaluator", "modern_metrics", "multimodality", "r_precision",
    "save_evaluator", "store_pairs", "train_evaluator", "train_from_store", "estimate",
]  # fmt: skip
