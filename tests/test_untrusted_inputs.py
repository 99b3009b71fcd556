"""Untrusted files and values (issue 21): readers take regular files only, with a byte bound; a store or a
checkpoint with garbage in it is one line naming the file and field; what a checkpoint may make kinetext do."""

from __future__ import annotations

import json
import os
import threading

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from model_fixtures import ENCODER_INFO, bundle_of, synthetic_store, tiny_config
from synthetic_data import write_kitml_folder

from kinetext import cli
from kinetext.data.prepare import PrepareConfig, discover
from kinetext.data.store import DatasetStore, StoreFormatError
from kinetext.io.bvh import parse_bvh
from kinetext.io.humanml3d import read_joints
from kinetext.io.textfile import read_bytes_limited, read_utf8
from kinetext.models.bundle import CheckpointError, load_bundle, save_bundle
from kinetext.models.registry import build_model
from kinetext.motion.types import MotionFormatError
from kinetext.render.export import read_motion_file
from kinetext.text.encoders import checkpoint_encoder_spec


def _in_thread(fn, timeout=10.0):
    """Run fn; fail (instead of hanging the suite) if it takes over `timeout` s."""
    out: dict = {}

    def target():
        try:
            out["value"] = fn()
        except BaseException as e:  # noqa: BLE001 (handed back to the test)
            out["error"] = e

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(timeout)
    assert not t.is_alive(), "the reader hung"
    if "error" in out:
        raise out["error"]
    return out.get("value")


# ---- regular files only, bounded --------------------------------------------------------------------------------

READERS = [
    ("bvh", lambda p: parse_bvh(p)),
    ("npy", lambda p: read_joints(p)),
    ("json", lambda p: read_motion_file(p)),
    ("npy", lambda p: read_motion_file(p, fps=12.5)),
    ("txt", lambda p: read_utf8(p, "text file", 1000)),
]


@pytest.mark.parametrize(("ext", "reader"), READERS)
def test_a_fifo_is_refused_not_waited_on(tmp_path, ext, reader):
    fifo = tmp_path / f"f.{ext}"
    os.mkfifo(fifo)
    with pytest.raises(MotionFormatError, match=r"FIFO, not a regular file"):
        _in_thread(lambda: reader(fifo))


@pytest.mark.parametrize(("ext", "reader"), READERS)
def test_a_symlink_to_dev_zero_is_refused(tmp_path, ext, reader):
    link = tmp_path / f"z.{ext}"
    link.symlink_to("/dev/zero")
    with pytest.raises(MotionFormatError, match=r"character device, not a regular file"):
        _in_thread(lambda: reader(link))


def test_render_of_a_fifo_is_one_line(tmp_path, capsys):
    fifo = tmp_path / "f.bvh"
    os.mkfifo(fifo)
    rc = _in_thread(lambda: cli.main(["render", "--input", str(fifo), "-o", str(tmp_path / "x.npy")]))
    assert rc == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "FIFO, not a regular file" in err


def test_prepare_discovery_skips_fifos_and_devices(tmp_path):
    src = write_kitml_folder(tmp_path / "kit", n=2)
    os.mkfifo(src / "00009_mmm.xml")
    (src / "00010_mmm.xml").symlink_to("/dev/zero")
    items = discover(PrepareConfig(source="kitml", input=src, out=tmp_path / "s"))
    assert [os.path.basename(i) for i in items] == ["00001_mmm.xml", "00002_mmm.xml"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(size=st.integers(0, 5000), limit=st.integers(0, 5000), kind=st.sampled_from(["file", "dir", "fifo", "link"]))
def test_bounded_reader_property(tmp_path_factory, size, limit, kind):
    """For every size, limit and file type: the bytes when a regular file fits, else one MotionFormatError."""
    d = tmp_path_factory.mktemp("r")
    p = d / "x.bin"
    data = os.urandom(size)
    if kind == "file":
        p.write_bytes(data)
    elif kind == "dir":
        p.mkdir()
    elif kind == "fifo":
        os.mkfifo(p)
    else:
        (d / "target").write_bytes(data)
        p.symlink_to(d / "target")
    if kind in ("file", "link") and size <= limit:
        assert _in_thread(lambda: read_bytes_limited(p, "file", limit)) == data
    else:
        with pytest.raises(MotionFormatError) as e:
            _in_thread(lambda: read_bytes_limited(p, "file", limit))
        assert str(p) in str(e.value) and "\n" not in str(e.value)


# ---- a store with garbage in it ---------------------------------------------------------------------------------


@pytest.fixture
def store_dir(tmp_path):
    return synthetic_store(tmp_path / "s", n_train=4, n_val=2).path


def _edit_index(store_dir, fn):
    f = store_dir / "index.json"
    index = json.loads(f.read_text())
    fn(index)
    f.write_text(json.dumps(index))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda i: i.update(clips=None), "field 'clips' must be a list, got NoneType"),
        (lambda i: i["clips"][0].update(start=1.5), "field 'start' must be a whole number, got '1.5'"),
        (lambda i: i["clips"][0].update(frames="10"), "field 'frames' must be a whole number"),
        (lambda i: i["clips"][0].update(sentences=[1, 2]), "field 'sentences' must be a list of strings"),
        (lambda i: i.update(fps="fast"), "field 'fps' must be a number in (0, 1000], got 'fast'"),
        (lambda i: i.update(version="1"), "field 'version' must be a whole number"),
        (lambda i: i["clips"].__setitem__(0, 7), "a clip must be a JSON object, got int"),
    ],
)
def test_store_index_garbage_is_one_line(store_dir, edit, message):
    _edit_index(store_dir, edit)
    with pytest.raises(StoreFormatError) as e:
        DatasetStore.open(store_dir)
    assert message in str(e.value) and "index.json" in str(e.value)


def test_store_truncated_and_wrong_arrays(store_dir):
    f = store_dir / "features.npy"
    f.write_bytes(f.read_bytes()[:-1000])
    with pytest.raises(StoreFormatError, match=r"features.npy: not a readable .npy array: .*truncated"):
        DatasetStore.open(store_dir)


@pytest.mark.parametrize(
    ("mean", "std", "message"),
    [
        (np.zeros(3), np.ones(64), r"'mean' has shape \(3,\), expected \(64,\)"),
        (np.full(64, np.nan), np.ones(64), "'mean' holds non-finite values"),
        (np.zeros(64), np.zeros(64), "'std' must be positive"),
    ],
)
def test_store_bad_statistics(store_dir, mean, std, message):
    with open(store_dir / "stats.npz", "wb") as fh:
        np.savez(fh, mean=mean, std=std, split=np.array("train"))
    with pytest.raises(StoreFormatError, match=message):
        DatasetStore.open(store_dir)


def test_store_index_nested_deep_is_one_line(store_dir):
    (store_dir / "index.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(StoreFormatError, match="index.json"):
        DatasetStore.open(store_dir)


# ---- checkpoints: garbage in the header, and what a checkpoint may make kinetext do -------------------------------


def _checkpoint(path, **header):
    """A toy checkpoint, its header fields replaced by `header` (JSON values)."""
    from safetensors import safe_open
    from safetensors.torch import save_file

    cfg = tiny_config()
    cfg.model.text_dim = 24
    torch.manual_seed(0)
    model = build_model(cfg)
    save_bundle(path, bundle_of(model, cfg, np.zeros(64), np.ones(64), ENCODER_INFO, "medoid_first_frame", None, 12.5))
    if header:
        with safe_open(str(path), framework="pt") as f:
            meta, tensors = f.metadata(), {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
        for k, v in header.items():
            if v is None:
                meta.pop(k, None)
            else:
                meta[k] = v if isinstance(v, str) and k == "config" else json.dumps(v)
        save_file(tensors, str(path), metadata=meta)
    return path


def _config_with(**model):
    cfg = tiny_config()
    cfg.model.text_dim = 24
    d = cfg.to_dict()
    d["model"].update(model)
    return d


@pytest.mark.parametrize(
    ("header", "message"),
    [
        ({"fps": "fast"}, "header field 'fps' must be a number in (0, 1000], got 'fast'"),
        ({"fps": 1e9}, "header field 'fps' must be a number"),
        ({"length_model": {"weights": [float("nan")], "bias": 1.0}}, "length model in the header holds non-finite"),
        ({"stats": {"mean": [float("nan")] * 64, "std": [1.0] * 64}}, "non-finite mean"),
        ({"initial_pose": {"method": "x", "values": [1e30] * 64}}, "initial pose in the header must hold finite"),
        ({"config": _config_with(two_stream="yes")}, "ModelConfig.two_stream must be a bool, got 'yes'"),
        ({"weights_sha256": None}, "has no weights_sha256"),
    ],
)
def test_checkpoint_header_garbage_is_refused(tmp_path, header, message):
    path = _checkpoint(tmp_path / "c.safetensors", **header)
    with pytest.raises(CheckpointError) as e:
        load_bundle(path)
    assert message in str(e.value) and str(path) in str(e.value) and "\n" not in str(e.value)


def test_checkpoint_config_nested_deep(tmp_path):
    deep = '{"model": ' * 50_000 + "{}" + "}" * 50_000
    path = _checkpoint(tmp_path / "c.safetensors", config=deep)
    with pytest.raises(CheckpointError, match="nested too deeply"):
        load_bundle(path)


def test_a_checkpoint_without_checksum_loads_only_when_trusted(tmp_path):
    path = _checkpoint(tmp_path / "c.safetensors", weights_sha256=None)
    assert load_bundle(path, trust=True).trusted


def test_checkpoint_text_encoder_policy(tmp_path):
    assert checkpoint_encoder_spec("minilm") == "minilm" and checkpoint_encoder_spec("glove") == "glove"
    with pytest.raises(ValueError, match=r"a local model folder; .*--trust-checkpoint"):
        checkpoint_encoder_spec("bert:/any/dir:1,2")
    assert checkpoint_encoder_spec("bert:/any/dir:1,2", trust=True) == "bert:/any/dir:1,2"
    # through generate: the header names a local folder -> refused before anything is loaded from it
    info = {"spec": f"bert:{tmp_path}/model:1,2", "identity": "x", "dim": 24}
    path = _checkpoint(tmp_path / "c.safetensors", text_encoder=info)
    rc = cli.main(["generate", "a person walks", "--checkpoint", str(path), "-o", str(tmp_path / "x.npy")])
    assert rc == 1 and not (tmp_path / "x.npy").exists()


def test_checkpoint_identity_mismatch_is_an_error_unless_trusted(tmp_path, capsys):
    from kinetext.text.encoders import make_encoder

    glove = make_encoder("glove")
    cfg = tiny_config()
    cfg.model.text_dim = glove.dim
    path = tmp_path / "g.safetensors"
    info = {"spec": "glove", "identity": glove.identity + "-other", "dim": glove.dim}
    save_bundle(
        path, bundle_of(build_model(cfg), cfg, np.zeros(64), np.ones(64), info, "medoid_first_frame", None, 12.5)
    )
    argv = ["generate", "a person walks", "--checkpoint", str(path), "--frames", "10", "-o", str(tmp_path / "x.npy")]
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert "word features differ; pass --trust-checkpoint" in err and len(err.strip().splitlines()) == 1
    assert cli.main([*argv, "--trust-checkpoint"]) == 0
    assert "warning" in capsys.readouterr().err


def test_bvh_channels_of_1e30_are_refused_not_read_as_positions(tmp_path):
    from synthetic_data import write_kit_bvh

    from kinetext.io.bvh import read_bvh

    rig, _ = write_kit_bvh(tmp_path / "kit.bvh")
    lines = (tmp_path / "kit.bvh").read_text().splitlines()
    row = lines[-2].split()
    row[0] = "1e30"  # root x position of frame 1
    lines[-2] = " ".join(row)
    (tmp_path / "kit.bvh").write_text("\n".join(lines) + "\n")
    with pytest.raises(MotionFormatError, match=r"kit.bvh: frame 1: joint positions beyond 1e\+07 mm"):
        read_bvh(tmp_path / "kit.bvh", rig=str(rig))
