"""Shared fixtures: where the real data lives, and how tests that need it skip (or fail, in CI)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "experiments"))  # research scripts outside the package, imported by their tests


# Generation snaps clauses onto a locally built sentence bank when there is one (kinetext.generation.snap): the
# suite reads clauses as written unless a test builds a bank, whatever banks this machine's cache holds.
os.environ["KINETEXT_SENTENCE_BANK"] = str(REPO / ".no-sentence-bank-in-tests.safetensors")


def shared_dir() -> Path:
    return Path(os.environ.get("KINETEXT_SHARED", REPO.parent / "shared"))


def cache_dir() -> Path:
    p = Path(os.environ.get("KINETEXT_CACHE", Path.home() / ".cache" / "kinetext-data"))
    p.mkdir(parents=True, exist_ok=True)
    return p


def _missing(what: str) -> None:
    msg = f"{what} not found (set KINETEXT_SHARED, KINETEXT_BANDAI_DIR or KINETEXT_CMU_DIR)"
    if os.environ.get("KINETEXT_REQUIRE_DATA"):
        pytest.fail(msg + " and KINETEXT_REQUIRE_DATA is set", pytrace=False)
    pytest.skip(msg)


@pytest.fixture(scope="session")
def kitml_dir() -> Path:
    d = shared_dir() / "data" / "kit-ml"
    if not (d / "00001_mmm.xml").exists():
        _missing(f"KIT-ML sample {d}/00001_mmm.xml")
    return d


@pytest.fixture(scope="session")
def bandai_dir() -> Path:
    """The unpacked Bandai-Namco data (the folder holding Bandai-Namco-Research-Motiondataset-1 and -2)."""
    if "KINETEXT_BANDAI_DIR" in os.environ:
        d = Path(os.environ["KINETEXT_BANDAI_DIR"])
    else:
        d = cache_dir()
        if not (d / "Bandai-Namco-Research-Motiondataset-2").exists():
            tar = shared_dir() / "data" / "bandai-namco-motion.tar.xz"
            if not tar.exists():
                _missing(str(tar))
            subprocess.run(["tar", "xJf", str(tar), "-C", str(d)], check=True)
    if not (d / "Bandai-Namco-Research-Motiondataset-2" / "data").exists():
        _missing(f"Bandai-Namco data under {d}")
    return d


@pytest.fixture(scope="session")
def bandai_loaded(bandai_dir):
    """Every Bandai clip read, resampled to 12.5 Hz, put on the floor and checked by the prepare pipeline
    (once per session, on all cores): (work items, loaded clips, skipped clips)."""
    from kinetext.data.prepare import PrepareConfig, discover, load_all

    cfg = PrepareConfig(source="bandai", input=bandai_dir, out=bandai_dir / "unused", progress=False)
    items = discover(cfg)
    loaded, skipped, _ = load_all(cfg, items)
    return items, loaded, skipped


@pytest.fixture(scope="session")
def cmu_dir() -> Path:
    """The unpacked CMU archive (the cmu-mocap folder): $KINETEXT_CMU_DIR, else unpacked once from
    ../shared/data/cmu-mocap-3djoints.tar.xz into the cache."""
    if "KINETEXT_CMU_DIR" in os.environ:
        d = Path(os.environ["KINETEXT_CMU_DIR"])
    else:
        d = cache_dir() / "cmu-mocap"
        if not (d / "cmu-trials.csv").exists():
            tar = shared_dir() / "data" / "cmu-mocap-3djoints.tar.xz"
            if not tar.exists():
                _missing(str(tar))
            subprocess.run(["tar", "xJf", str(tar), "-C", str(cache_dir())], check=True)
    if not (d / "cmu-trials.csv").exists() or not (d / "mocap_3djoints").is_dir():
        _missing(f"CMU archive under {d}")
    return d


@pytest.fixture(scope="session")
def kitml_annotations() -> Path:
    f = shared_dir() / "data" / "kit-ml" / "annotations.json"
    if not f.exists():
        _missing(str(f))
    return f


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """One torch thread for the whole suite: the test machine's 2 cores are shared, and 2 contended threads run
    several times slower."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
