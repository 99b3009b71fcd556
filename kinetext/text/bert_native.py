"""A BERT forward without `transformers`: the `tokenizers` library plus stock torch modules.

Hand-wired because `import transformers` (torch._dynamo, torch.distributed.tensor, hub code) dominates the cold start.
Covers plain BERT only (`model_type` "bert", exact GELU, absolute positions, encoder-only, tokenizer.json and a single
model.safetensors); `supports` says whether a model directory qualifies, anything else stays on transformers.
The two objects mimic the small part of the transformers API that `BertLayerEncoder` calls: the tokenizer's
`__call__(..., is_split_into_words=True, padding=...)` -> ids + `word_ids(b)`, and the model's
`__call__(input_ids=, token_type_ids=, attention_mask=, output_hidden_states=True).hidden_states`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from types import SimpleNamespace

BACKEND_ENV = "KINETEXT_TEXT_BACKEND"
BACKENDS = ("auto", "transformers")
WEIGHTS_FILE = "model.safetensors"
TOKENIZER_FILE = "tokenizer.json"


class NotNative(Exception):
    """The directory passed `supports` but its files do not map onto this module: use transformers instead."""


def requested_backend() -> str:
    """`KINETEXT_TEXT_BACKEND`: unset / "auto" = native where `supports`, "transformers" = always transformers."""
    value = os.environ.get(BACKEND_ENV, "").strip().lower() or "auto"
    if value not in BACKENDS:
        raise ValueError(f"{BACKEND_ENV}={value!r}: use one of {', '.join(BACKENDS)} (or leave it unset)")
    return value


def supports(model_dir: str | os.PathLike, config: dict) -> bool:
    """Whether this module computes exactly what transformers' BertModel does for `model_dir` (config = config.json)."""
    path = Path(model_dir)
    return (
        config.get("model_type") == "bert"
        and config.get("hidden_act") == "gelu"
        and config.get("position_embedding_type", "absolute") == "absolute"
        and not config.get("is_decoder", False)
        and not config.get("add_cross_attention", False)
        and (path / TOKENIZER_FILE).is_file()
        and (path / WEIGHTS_FILE).is_file()
    )


class NativeEncoding(dict):
    """What the tokenizer returns: input_ids / token_type_ids / attention_mask and `word_ids(b)`.

    Values are (B, T) long tensors with tensors=True, else lists of lists (a plain list for a single sequence).
    """

    def __init__(self, encodings: list, *, tensors: bool, single: bool) -> None:
        def column(name: str):
            rows = [getattr(e, name) for e in encodings]
            if tensors:
                import torch

                return torch.tensor(rows, dtype=torch.long)
            return rows[0] if single else rows

        super().__init__(
            input_ids=column("ids"), token_type_ids=column("type_ids"), attention_mask=column("attention_mask")
        )
        self._encodings = encodings

    def word_ids(self, batch_index: int = 0) -> list[int | None]:
        return list(self._encodings[batch_index].word_ids)


class NativeTokenizer:
    """tokenizer.json through `tokenizers`, called like a transformers fast tokenizer on pre-split words.

    Truncation is off (as transformers does when not asked to truncate) so an over-long sentence stays long and the
    caller can report it; padding is to the longest sequence of the batch, with the pad token of tokenizer.json.
    """

    is_fast = True

    def __init__(self, model_dir: str | os.PathLike) -> None:
        from tokenizers import Tokenizer

        path = Path(model_dir) / TOKENIZER_FILE
        text = path.read_text(encoding="utf-8")
        padding = json.loads(text).get("padding") or {}
        pad_token = padding.get("pad_token", "[PAD]")
        # two fixed-configuration copies, so that a call changes no shared state (threads may encode at once)
        self._plain, self._padded = Tokenizer.from_str(text), Tokenizer.from_str(text)
        pad_id = self._plain.token_to_id(pad_token)
        if pad_id is None:
            raise NotNative(f"{path}: no pad token {pad_token!r} in the vocabulary")
        for tok in (self._plain, self._padded):
            tok.no_truncation()
            tok.no_padding()
        self._padded.enable_padding(pad_id=pad_id, pad_type_id=int(padding.get("pad_type_id", 0)), pad_token=pad_token)

    def tokenize(self, text: str) -> list[str]:
        """The word pieces of `text`, without special tokens (as transformers' `tokenize`)."""
        return list(self._plain.encode(text, add_special_tokens=False).tokens)

    def __call__(
        self,
        words: list[str] | list[list[str]],
        *,
        is_split_into_words: bool,
        padding: bool = False,
        return_tensors: str | None = None,
    ) -> NativeEncoding:
        if not is_split_into_words:
            raise ValueError("NativeTokenizer takes pre-split words only (is_split_into_words=True)")
        if return_tensors not in (None, "pt"):
            raise ValueError(f"return_tensors must be None or 'pt', got {return_tensors!r}")
        single = not words or isinstance(words[0], str)
        batch = [words] if single else words
        tok = self._padded if padding else self._plain
        encodings = tok.encode_batch([list(ws) for ws in batch], is_pretokenized=True)
        return NativeEncoding(encodings, tensors=return_tensors == "pt", single=single)


def _native_model_class():
    import torch
    from torch import nn
    from torch.nn import functional as F

    class NativeBertModel(nn.Module):
        """BERT's encoder: embeddings + LayerNorm, then one post-LN `nn.TransformerEncoderLayer` per BERT layer."""

        def __init__(self, config: dict) -> None:
            super().__init__()
            hidden = int(config["hidden_size"])
            eps = float(config.get("layer_norm_eps", 1e-12))
            self.word_embeddings = nn.Parameter(torch.empty(int(config["vocab_size"]), hidden), requires_grad=False)
            self.position_embeddings = nn.Parameter(
                torch.empty(int(config["max_position_embeddings"]), hidden), requires_grad=False
            )
            self.token_type_embeddings = nn.Parameter(
                torch.empty(int(config.get("type_vocab_size", 2)), hidden), requires_grad=False
            )
            self.embedding_norm = nn.LayerNorm(hidden, eps=eps)
            self.layers = nn.ModuleList(
                nn.TransformerEncoderLayer(
                    hidden,
                    int(config["num_attention_heads"]),
                    int(config["intermediate_size"]),
                    dropout=0.0,
                    activation="gelu",
                    layer_norm_eps=eps,
                    batch_first=True,
                    norm_first=False,
                )
                for _ in range(int(config["num_hidden_layers"]))
            )

        def load_bert_weights(self, weights: dict) -> None:
            """Map a transformers BertModel state dict (with or without the "bert." prefix) onto these modules."""
            pre = "" if "embeddings.word_embeddings.weight" in weights else "bert."

            def w(name: str):
                key = pre + name
                if key not in weights:
                    raise NotNative(f"weight {key!r} missing")
                return weights[key]

            state = {
                "word_embeddings": w("embeddings.word_embeddings.weight"),
                "position_embeddings": w("embeddings.position_embeddings.weight"),
                "token_type_embeddings": w("embeddings.token_type_embeddings.weight"),
                "embedding_norm.weight": w("embeddings.LayerNorm.weight"),
                "embedding_norm.bias": w("embeddings.LayerNorm.bias"),
            }
            for i in range(len(self.layers)):
                src, dst = f"encoder.layer.{i}.", f"layers.{i}."
                qkv = [f"{src}attention.self.{p}" for p in ("query", "key", "value")]
                state |= {
                    dst + "self_attn.in_proj_weight": torch.cat([w(q + ".weight") for q in qkv]),
                    dst + "self_attn.in_proj_bias": torch.cat([w(q + ".bias") for q in qkv]),
                    dst + "self_attn.out_proj.weight": w(src + "attention.output.dense.weight"),
                    dst + "self_attn.out_proj.bias": w(src + "attention.output.dense.bias"),
                    dst + "norm1.weight": w(src + "attention.output.LayerNorm.weight"),
                    dst + "norm1.bias": w(src + "attention.output.LayerNorm.bias"),
                    dst + "linear1.weight": w(src + "intermediate.dense.weight"),
                    dst + "linear1.bias": w(src + "intermediate.dense.bias"),
                    dst + "linear2.weight": w(src + "output.dense.weight"),
                    dst + "linear2.bias": w(src + "output.dense.bias"),
                    dst + "norm2.weight": w(src + "output.LayerNorm.weight"),
                    dst + "norm2.bias": w(src + "output.LayerNorm.bias"),
                }
            self.load_state_dict({k: v.float() for k, v in state.items()}, strict=True)

        def forward(self, input_ids, token_type_ids=None, attention_mask=None, output_hidden_states: bool = True):
            n_tok = input_ids.shape[1]
            if token_type_ids is None:
                token_type_ids = torch.zeros_like(input_ids)
            x = (
                F.embedding(input_ids, self.word_embeddings)
                + F.embedding(token_type_ids, self.token_type_embeddings)
                + self.position_embeddings[:n_tok]
            )
            x = self.embedding_norm(x)
            pad = None if attention_mask is None else attention_mask == 0  # True = a padding key, not attended to
            hidden_states = [x]
            for layer in self.layers:
                x = layer(x, src_key_padding_mask=pad)
                hidden_states.append(x)
            return SimpleNamespace(last_hidden_state=x, hidden_states=tuple(hidden_states))

    return NativeBertModel


def load(model_dir: str | os.PathLike, config: dict):
    """(tokenizer, model in eval mode) for a directory that `supports` accepts; NotNative if its files do not map."""
    from safetensors.torch import load_file

    path = Path(model_dir)
    tokenizer = NativeTokenizer(path)
    model = _native_model_class()(config)
    model.load_bert_weights(load_file(str(path / WEIGHTS_FILE)))
    return tokenizer, model.eval().requires_grad_(False)
