"""Model families by checkpoint (kinetext.generation.families): the paper's family is the default, a registered
family claims its own files, and `Generator.load` and `kinetext evaluate` reach every family through it."""

from __future__ import annotations

import pytest

from kinetext.generation import families
from kinetext.generation.generate import BUNDLED_CHECKPOINT, Generator


def test_the_registry_lists_the_families_and_refuses_unknown_names():
    assert families.families()[:2] == ["paper", "tokens"]
    assert families.get_family("tokens").method == "kinetext tokens"
    with pytest.raises(ValueError, match="unknown model family 'diffusion' \\(registered: tokens"):
        families.get_family("diffusion")
    with pytest.raises(ValueError, match="'paper' is the default family"):
        families.register_family(families.Family("paper", "", "", lambda p: True, lambda p, **kw: None))


def test_paper_files_and_other_files_belong_to_the_default_family(tmp_path):
    assert families.family_of(BUNDLED_CHECKPOINT) is None  # the paper model's own loader judges it
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a checkpoint")
    assert families.family_of(junk) is None
    assert families.family_of(tmp_path / "missing.safetensors") is None


def test_a_registered_family_plugs_in_at_one_place(tmp_path, monkeypatch):
    """A new family registers a Family; `Generator.load` then returns its generator for its files, passing fit and
    lexicon through, and leaves every other file to the paper family."""
    monkeypatch.setattr(families, "_FAMILIES", dict(families._FAMILIES))
    loaded = []

    class Fake:
        fps = 20.0

    def load(path, fit, lexicon=True, **options):
        loaded.append((path.name, fit, lexicon))
        return Fake()

    fam = families.register_family(families.Family("fake", "a test family", "fake rows",
                                                   lambda p: p.suffix == ".fake", load))  # fmt: skip
    path = tmp_path / "model.fake"
    path.write_bytes(b"x")
    assert families.family_of(path) is fam and "fake" in families.families()
    assert isinstance(Generator.load(path, fit=None, lexicon=False), Fake)
    assert loaded == [("model.fake", None, False)]
    assert isinstance(Generator.load(), Generator)  # the bundled paper model: still the paper family's
