"""Generation end to end on a small checkpoint made here (the paper's model at toy size, GloVe words): every
output format from one generation, BVH round trip, clauses joined, seeds without effect, batch mode, lengths."""

from __future__ import annotations

import copy
import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from model_fixtures import bundle_of, tiny_config
from PIL import Image
from synthetic_motion import walking_turning

from kinetext import cli
from kinetext.generation import generate as generate_mod
from kinetext.generation.generate import BUNDLED_CHECKPOINT, Generator, resolve_checkpoint
from kinetext.generation.request import GenerationRequest
from kinetext.generation.road import MotionGenerator
from kinetext.io.bvh import parse_bvh, read_bvh
from kinetext.models.base import MotionFamily
from kinetext.models.bundle import Body, LengthPart, save_bundle
from kinetext.models.length import fit_length_model, pool_words
from kinetext.models.registry import build_model
from kinetext.motion.representation import part_channels, to_features
from kinetext.render.export import read_motion_file
from kinetext.render.stick import find_ffmpeg
from kinetext.skeleton import PARENTS

FPS = 12.5
SHORT = "a person waves"
LONG = "a person walks forward slowly then turns around and walks back"
TWO = "a person walks forward, then waves"


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    from kinetext.text.encoders import make_encoder

    enc = make_encoder("glove")
    cfg = tiny_config()
    cfg.model.text_dim = enc.dim
    torch.manual_seed(0)
    model = build_model(cfg)
    feats = to_features(walking_turning(80))
    mean, std = feats.mean(0), feats.std(0) + 1.0
    with torch.no_grad():
        model.default_initial_pose.copy_(torch.from_numpy((feats[0] - mean) / std))
    table = {SHORT: 25, "a man bows": 35, "someone jumps": 30, "a person walks forward": 90, LONG: 250}
    sentences = [s for s in table for _ in range(3)]
    length = fit_length_model(pool_words(enc.encode(sentences)), np.array([table[s] for s in sentences]), fps=FPS)
    info = {"spec": "glove", "identity": enc.identity, "dim": enc.dim}
    path = tmp_path_factory.mktemp("ckpt") / "toy.safetensors"
    return save_bundle(path, bundle_of(model, cfg, mean, std, info, "medoid_first_frame", length.to_dict(), FPS))


@pytest.fixture(scope="module")
def gen(checkpoint):
    torch.set_num_threads(1)
    return Generator.load(checkpoint)


def test_every_output_format_from_one_generation(tmp_path, checkpoint, gen):
    names = ["m.npy", "m.json", "m.bvh", "m.gif", "m.html", "m.png"] + (["m.mp4"] if find_ffmpeg() else [])
    argv = ["generate", TWO, "--checkpoint", str(checkpoint), "--seconds", "2", "--seed", "3", "--dpi", "30"]
    for n in names:
        argv += ["-o", str(tmp_path / n)]
    assert cli.main(argv) == 0
    want = gen.generate(TWO, seconds=2, seed=3)
    assert want.frames == 25
    npy = np.load(tmp_path / "m.npy")
    assert npy.shape == (25, 21, 3) and np.array_equal(npy, want.positions)
    d = json.loads((tmp_path / "m.json").read_text())
    assert (d["fps"], d["frames"], d["sentence"], d["seed"]) == (FPS, 25, TWO, 3)
    assert d["model_id"].startswith("toy.safetensors") and len(d["segments"]) == 2
    assert np.abs(read_motion_file(tmp_path / "m.json").positions - npy).max() < 0.01
    bvh = parse_bvh(tmp_path / "m.bvh")
    assert bvh.motion.shape[0] == 25 and bvh.fps == pytest.approx(FPS)
    gif = Image.open(tmp_path / "m.gif")
    assert gif.n_frames == 25 and gif.info["duration"] == 80
    assert '"frames": 25' in (tmp_path / "m.html").read_text() or '"frames":25' in (tmp_path / "m.html").read_text()
    assert Image.open(tmp_path / "m.png").size[0] > 100
    if find_ffmpeg():
        import imageio_ffmpeg

        frames = imageio_ffmpeg.read_frames(str(tmp_path / "m.mp4"))
        assert next(frames)["fps"] == pytest.approx(FPS) and sum(1 for _ in frames) == 25


def test_bvh_round_trip_of_a_generated_motion(tmp_path, gen):
    from kinetext.io.bvh_write import write_bvh

    p = gen.generate(LONG, frames=40).positions.astype(np.float64)
    back = read_bvh(write_bvh(tmp_path / "g.bvh", p, FPS), rig="kinetext").positions
    dev = np.zeros(p.shape[:2])  # what fixed (median) bone lengths must give up: the length change along the chain
    for j in range(1, 21):
        length = np.linalg.norm(p[:, j] - p[:, PARENTS[j]], axis=-1)
        dev[:, j] = dev[:, PARENTS[j]] + np.abs(length - np.median(length))
    err = np.linalg.norm(back - p, axis=-1)
    assert np.all(err <= dev + 0.05)
    assert err[:, 0].max() < 0.01


def test_clauses_are_joined_pose_and_position_continuing(gen):
    r = gen.generate(TWO, frames=30)
    (a, b) = r.segments
    assert (a["start"], a["end"], b["start"], b["end"]) == (0, a["end"], a["end"], 30)
    assert a["upper"] == "a person walks forward" and b["upper"] == "a person waves"
    # segment 2 is decoded from segment 1's last pose: regenerate it alone from that pose
    norm = (r.features - gen.mean) / gen.std
    words, lengths = gen._pad(["a person waves"])
    with torch.no_grad():
        alone = gen.model.generate(words, lengths, b["end"] - b["start"], torch.from_numpy(norm[a["end"] - 1])[None])
    assert np.abs(alone[0].numpy() - norm[b["start"] :]).max() < 1e-3  # float32 de- and re-normalisation
    # positions continue: the root moves no more at the join than elsewhere
    step = np.linalg.norm(np.diff(r.positions[:, 0, [0, 2]], axis=0), axis=-1)
    assert step[a["end"] - 1] <= 3 * np.median(step) + 1.0
    whole = gen.generate(TWO, frames=30, split=False)
    assert len(whole.segments) == 1 and not np.allclose(whole.positions, r.positions)


def test_while_is_composed_on_the_two_streams(gen):
    r = gen.generate("a person walks forward while waving both hands", frames=20)
    (seg,) = r.segments
    assert seg["upper"] == "a person is waving both hands" and seg["lower"] == "a person walks forward"
    swapped = gen.generate("a person waves both hands while walking forward", frames=20)
    (seg2,) = swapped.segments
    assert seg2["upper"] == "a person waves both hands" and seg2["lower"] == "a person is walking forward"
    # the toy model's outputs start near "hold the pose"; random weights make the two clauses' motions differ
    g2 = copy.copy(gen)
    g2.model = copy.deepcopy(gen.model)
    torch.manual_seed(5)
    with torch.no_grad():
        for prm in g2.model.parameters():
            prm.copy_(torch.randn_like(prm) * (3.0 / max(1, prm.shape[-1]) ** 0.5))
    r = g2.generate("a person walks forward while waving both hands", frames=20)
    up = g2.generate("a person is waving both hands", frames=20, split=False).features
    lo = g2.generate("a person walks forward", frames=20, split=False).features
    parts = part_channels()
    arms = np.concatenate([parts["left_arm"], parts["right_arm"]])
    legs = np.concatenate([parts["left_leg"], parts["right_leg"]])
    # frame 0 is one decoder step from the shared start pose: the arm channels' change comes from the upper
    # stream alone (its code: the upper clause's), the legs' from the lower stream alone
    for ch, own, other in ((arms, up, lo), (legs, lo, up)):
        err = np.abs(r.features[0, ch] - own[0, ch]).max()  # float32 rounding only
        assert err < 0.01 * np.abs(own[0, ch] - other[0, ch]).max()  # ... against the two clauses' difference

    def dist(a, b, ch):
        return float(np.abs(a[:, ch] - b[:, ch]).mean())

    # over the whole motion (the streams then interact through the fed-back trunk channels): the arms stay
    # nearer the upper clause decoded alone, the legs nearer the lower clause
    assert dist(r.features, up, arms) < dist(r.features, lo, arms)
    assert dist(r.features, lo, legs) < dist(r.features, up, legs)


def test_seed_has_no_effect_and_batches_match_single_runs(gen):
    a = gen.generate(LONG, frames=16, seed=7).positions
    assert np.array_equal(a, gen.generate(LONG, frames=16, seed=0).positions)  # as documented: deterministic
    batch = gen.generate_batch([SHORT, LONG, TWO], frames=16, seed=7, batch_size=2)
    assert np.abs(batch[1].positions - a).max() < 0.05
    assert [g.frames for g in batch] == [16, 16, 16]


def test_default_length_from_the_checkpoint(gen):
    short, long_ = gen.predict_frames([SHORT, LONG])
    assert 15 <= short <= 45 and 150 <= long_ <= 300
    assert gen.generate(SHORT).frames == short
    assert gen.generate(SHORT, seconds=2.0).frames == 25
    assert gen.generate(SHORT, frames=17).frames == 17
    two = gen.generate(TWO)
    assert two.frames == sum(int(n) for n in gen.predict_frames(["a person walks forward", "a person waves"]))


def test_batch_mode_cli(tmp_path, checkpoint, gen):
    src = tmp_path / "s.txt"
    src.write_text(f"{SHORT}\n\n# a comment\n{TWO}\n")
    out = tmp_path / "out"
    argv = ["generate", "--from-file", str(src), "-o", str(out), "--format", "npy,bvh", "--checkpoint", str(checkpoint)]
    assert cli.main([*argv, "--seed", "5", "--frames", "20", "--quiet"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert [m["sentence"] for m in manifest["items"]] == [SHORT, TWO]
    stem = "0001_a-person-walks-forward-then-waves"
    assert manifest["items"][1]["files"] == [f"{stem}.npy", f"{stem}.bvh"]
    got = np.load(out / f"{stem}.npy")
    assert np.abs(got - gen.generate(TWO, frames=20, seed=5).positions).max() < 0.05


def test_errors_are_clear(tmp_path, checkpoint, monkeypatch, capsys):
    monkeypatch.setattr(generate_mod, "BUNDLED_CHECKPOINT", tmp_path / "none.safetensors")
    with pytest.raises(FileNotFoundError, match="bundled checkpoint is not installed"):
        resolve_checkpoint(None)
    assert BUNDLED_CHECKPOINT.name == "kinetext-bandai-cmu-cpu.safetensors"
    assert cli.main(["generate", SHORT, "--checkpoint", str(checkpoint), "-o", str(tmp_path / "a.avi")]) == 1
    assert "unknown output format '.avi'" in capsys.readouterr().err
    assert cli.main(["generate", SHORT, "--checkpoint", str(tmp_path / "missing.safetensors"), "-o", "x.npy"]) == 1
    assert "no such checkpoint" in capsys.readouterr().err


def test_bad_lengths(gen):
    with pytest.raises(ValueError, match="seconds"):
        gen.generate(SHORT, seconds=-1)
    with pytest.raises(ValueError, match="cannot hold 2 clauses"):
        gen.generate(TWO, frames=1)
    with pytest.raises(ValueError, match="empty sentence"):
        gen.generate_batch(["  "])


def test_render_item_beside_its_ground_truth(tmp_path, checkpoint):
    from kinetext.data.store import ClipRecord, DatasetStore

    truth = walking_turning(18)
    records = [ClipRecord("walk01", "walk01.bvh", [TWO], "test")]
    store = DatasetStore.write(tmp_path / "store", records, [truth], FPS, "test")
    gif, png = tmp_path / "cmp.gif", tmp_path / "cmp.png"
    argv = ["render", "--item", "walk01", "--store", str(store.path), "--checkpoint", str(checkpoint)]
    assert cli.main([*argv, "--dpi", "30", "-o", str(gif), "-o", str(png)]) == 0
    im = Image.open(gif)
    assert im.n_frames == 18 and im.size[0] > 1.5 * im.size[1]
    assert Image.open(png).size[0] > Image.open(png).size[1]
    assert cli.main([*argv[:1], "--item", "0", *argv[3:], "-o", str(tmp_path / "x.npy")]) == 1  # files: generate
    src = tmp_path / "m.npy"
    np.save(src, truth)
    assert cli.main(["render", "--input", str(src), "--fps", "12.5", "-o", str(tmp_path / "m.gif"), "--dpi", "30"]) == 0
    assert Image.open(tmp_path / "m.gif").n_frames == 18


def test_split_against_whole_on_composed_clips(tmp_path, gen):
    from compare_split_whole import compare_split_whole  # experiments/

    from kinetext.data.store import ClipRecord, DatasetStore

    segs = [{"start": 0, "end": 10, "sentence": "a person walks forward"}, {"start": 10, "end": 20, "sentence": SHORT}]
    records = [
        ClipRecord(f"c{i}", "c.bvh", [TWO], "test", kind="sequential", segments=segs, synthesised=True)
        for i in range(3)
    ]
    records.append(ClipRecord("single", "s.bvh", [SHORT], "test"))
    motions = [walking_turning(20 + 2 * i) for i in range(4)]
    store = DatasetStore.write(tmp_path / "store", records, motions, FPS, "test")
    c = compare_split_whole(gen, store, "test")
    assert c.items == 3 and c.kinds == {"sequential": 3, "superimposed": 0} and c.split_fraction == 1.0
    for mode in ("split", "whole"):
        assert np.isfinite(c.ape[mode]["Mean"]) and np.isfinite(c.ave[mode]["Mean"])
    assert c.ape["split"]["Mean"] != c.ape["whole"]["Mean"]
    assert c.ape["split"]["Root"] < 1e4


def test_while_on_a_single_stream_model_mixes_body_parts(tmp_path, checkpoint):
    from kinetext.models.bundle import load_bundle
    from kinetext.motion.representation import part_channels

    base = load_bundle(checkpoint)
    cfg = tiny_config("wo-2st")
    cfg.model.text_dim = base.config.model.text_dim
    torch.manual_seed(1)
    model = build_model(cfg)
    with torch.no_grad():
        model.default_initial_pose.copy_(base.model.default_initial_pose)
    path = save_bundle(tmp_path / "one.safetensors", replace(base, model=model, config=cfg))
    g = Generator.load(path)
    mixed = g.generate("a person walks forward while waving both hands", frames=15).features
    upper = g.generate("a person is waving both hands", frames=15).features
    lower = g.generate("a person walks forward", frames=15).features
    parts = part_channels()
    arms = np.concatenate([parts["left_arm"], parts["right_arm"]])
    rest = np.setdiff1d(np.arange(64), arms)
    assert np.allclose(mixed[:, arms], upper[:, arms], atol=1e-4)
    assert np.allclose(mixed[:, rest], lower[:, rest], atol=1e-4)


def test_a_broken_length_model_only_matters_without_a_length(tmp_path, checkpoint):
    from kinetext.models.bundle import load_bundle

    ck = load_bundle(checkpoint)
    broken = {"version": 1, "kind": "ridge-log-frames", "bias": 3.0}  # fields missing
    assert ck.length.model is not None and "'mean' missing" in LengthPart.decode(broken, ck.fps).error
    g = Generator(replace(ck, length=LengthPart.decode(broken, ck.fps)))
    assert g.generate(SHORT, frames=9).frames == 9
    with pytest.raises(ValueError, match="length model is unusable.*'mean' missing"):
        g.generate(SHORT)


def test_generation_ends_on_one_rigid_body_that_every_format_shows(tmp_path, checkpoint, gen):
    from test_plausibility import _bvh_forward_kinematics

    from kinetext.io.bvh_write import write_bvh
    from kinetext.motion.representation import from_features
    from kinetext.skeleton import JOINT_NAMES

    r = gen.generate(LONG, frames=60)
    lengths = np.linalg.norm(r.positions[:, 1:] - r.positions[:, list(PARENTS[1:])], axis=-1)
    # this checkpoint has no `body` header field: the bones of its default initial pose (a real frame)
    assert not gen.ckpt.body.stored and gen.ckpt.body.source == "default initial pose"
    assert np.allclose(lengths, gen.ckpt.body.lengths(), atol=1e-3)
    fk = _bvh_forward_kinematics(write_bvh(tmp_path / "g.bvh", r.positions, FPS))
    assert np.linalg.norm(np.stack([fk[n] for n in JOINT_NAMES], 1) - r.positions, axis=-1).max() <= 1.0
    raw = Generator.load(checkpoint, fit=None).generate(LONG, frames=60)
    assert np.array_equal(raw.positions, from_features(raw.features)) and np.array_equal(raw.features, r.features)
    assert not np.allclose(raw.positions, r.positions, atol=1.0)
    # a checkpoint that carries the body (training writes it) generates on that body
    ck = gen.ckpt
    body = {"bone_lengths_mm": [float(v) for v in 1.1 * ck.body.lengths()], "source": "test"}
    path = save_bundle(tmp_path / "body.safetensors", replace(ck, body=Body.decode(body)))
    p = Generator.load(path).generate(SHORT, frames=20).positions
    got = np.linalg.norm(p[:, 1:] - p[:, list(PARENTS[1:])], axis=-1)
    assert np.allclose(got, np.asarray(body["bone_lengths_mm"]), atol=1e-3)
    # the CLI's --no-fit writes the unfitted positions
    out = tmp_path / "raw.npy"
    assert (
        cli.main(["generate", LONG, "--checkpoint", str(checkpoint), "--frames", "60", "--no-fit", "-o", str(out)]) == 0
    )
    assert np.array_equal(np.load(out), raw.positions)


def test_a_batch_of_requests_equals_the_requests_one_at_a_time(gen):
    """`Generator.run` on a mixed list (lengths, clauses, given and own start poses, start states, seeds, split or
    not) gives each request what it gives that request alone, in order; `generate_batch` is `run`, bit for bit."""
    assert isinstance(gen, MotionGenerator) and isinstance(gen.model, MotionFamily)
    pose = gen.generate(SHORT, frames=9).features[-1]
    requests = [
        GenerationRequest(LONG, frames=40, seed=3),
        GenerationRequest(SHORT, frames=12, initial_pose=pose, start=((500.0, -200.0), 1.0)),
        GenerationRequest(TWO),  # its length model's, per clause
        GenerationRequest(TWO, frames=30, split=False, lexicon=False),
        GenerationRequest("a person waves while walking forward", frames=20, seed=3),
        GenerationRequest(SHORT, frames=7, initial_pose=pose),
    ]
    batch = gen.run(requests, batch_size=4)
    assert [g.frames for g in batch] == [40, 12, gen.planned_frames(TWO), 30, 20, 7]
    assert [len(g.segments) for g in batch] == [2, 1, 2, 1, 1, 1]
    assert [g.seed for g in batch] == [3, 0, 0, 0, 3, 0]
    for r, g in zip(requests, batch, strict=True):
        alone = gen.run([r])[0]
        assert alone.sentence == g.sentence and alone.segments == g.segments
        np.testing.assert_allclose(g.features, alone.features, rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(g.positions, alone.positions, atol=0.05)
    assert np.abs(batch[1].positions[0, 0, [0, 2]] - [500.0, -200.0]).max() < 200  # starts where it was put
    same = gen.generate_batch([SHORT, LONG], frames=12, initial_poses=np.stack([pose, pose]), batch_size=1)
    via = gen.run([GenerationRequest(s, 12, pose) for s in (SHORT, LONG)], batch_size=1)
    for a, b in zip(same, via, strict=True):
        assert np.array_equal(a.positions, b.positions) and np.array_equal(a.features, b.features)
    with pytest.raises(ValueError, match="initial_pose must be"):
        GenerationRequest(SHORT, initial_pose=np.zeros(3))
    with pytest.raises(ValueError, match="frames must be in"):
        gen.run([GenerationRequest(SHORT, frames=0)])
