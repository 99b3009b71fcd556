"""The judge can say no: each rule passes its own action's captured clips and fails the other actions' (a confusion
matrix over every captured Bandai clip), and every adversary fails: statues frozen, jittered, gliding, sliding,
sinking and rotating; one fixed motion judged as every action; a motion that does a bit of everything; time-reversed
and mirrored clips; one arm swung rigidly overhead."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinetext.data.corpus.measure import headings
from kinetext.evaluation.judge import NOT_JUDGED, OVERLAPS, RULES, judge, verdict
from kinetext.evaluation.judge_measures import measure
from kinetext.motion.mirror import mirror_positions
from kinetext.skeleton import JOINT_INDEX

FPS = 12.5
MIRROR = {"left": "right", "right": "left"}


@pytest.fixture(scope="module")
def captured(bandai_loaded):
    """Every captured Bandai clip whose action has a rule, by action."""
    _, loaded, _ = bandai_loaded
    by: dict[str, list[np.ndarray]] = defaultdict(list)
    for c in loaded:
        if c.labels["content"] in RULES:
            by[c.labels["content"]].append(np.asarray(c.positions, dtype=np.float64))
    return dict(by)


@pytest.fixture(scope="module")
def measured(captured):
    return {a: [measure(p, FPS) for p in clips] for a, clips in captured.items()}


def _passes(action: str, p: np.ndarray) -> bool:
    return judge(action, p, FPS).passed


def test_confusion_matrix(measured):
    """Own action >= 70 % (what a rule misses of captured motion is reported, not hidden); another action's clips
    <= 10 %, except the overlaps `OVERLAPS` names (a dash is a run, tired runs jog at walking pace, ...). Actions
    with fewer than 5 captured Bandai clips (kick: 1) are left to docs/evaluation.md's matrix over both corpora."""
    assert len(measured) >= 15
    bad = []
    for clips_of, clips in measured.items():
        if len(clips) < 5:
            continue
        for rule in RULES:
            rate = np.mean([verdict(rule, m).passed for m in clips])
            if rule == clips_of and rate < 0.7:
                bad.append(f"{rule} passes only {rate:.0%} of its own {len(clips)} clips")
            if rule != clips_of and rate > 0.1 and (clips_of, rule) not in OVERLAPS:
                bad.append(f"{rule} passes {rate:.0%} of {clips_of}'s {len(clips)} clips")
    assert not bad, bad


def _standing(captured) -> np.ndarray:
    return captured["raise-up-right-hand"][0][:1]


def _statues(captured) -> dict[str, np.ndarray]:
    pose, T = _standing(captured), 100
    t = np.arange(T)[:, None] / FPS
    out = {"frozen": np.repeat(pose, T, axis=0)}
    out["jittered"] = out["frozen"] + np.random.default_rng(0).normal(0, 1.0, out["frozen"].shape)
    glide = out["frozen"].copy()
    glide[:, :, 2] += 1500.0 * t
    out["gliding"] = glide
    fast = out["frozen"].copy()
    fast[:, :, 2] += 3000.0 * t
    out["gliding fast"] = fast
    slide = out["frozen"].copy()
    slide[:, :, 0] += 800.0 * t
    out["sliding sideways"] = slide
    sink = out["frozen"].copy()
    sink[:, :, 1] -= np.linspace(0.0, 300.0, T)[:, None]
    out["sinking"] = sink
    lift = out["frozen"].copy()
    lift[:, :, 1] += 300.0 * np.abs(np.sin(np.pi * t[:, 0] / 0.8))[:, None]
    out["bouncing"] = lift
    c = pose[0, JOINT_INDEX["root"]]
    out["rotating"] = np.stack([Rotation.from_euler("y", np.pi * k / (T - 1)).apply(pose[0] - c) + c for k in range(T)])
    return out


def test_statues_fail_every_rule(captured):
    for name, p in _statues(captured).items():
        passed = [a for a in RULES if _passes(a, p)]
        assert not passed, f"a {name} statue passes {passed}"
        assert "static" in judge("walk", p, FPS).reason, name


def test_one_arm_swung_rigidly_overhead(captured):
    """The right arm, rigid, swung up overhead and held: a raise of the right hand, and nothing else."""
    pose, T = _standing(captured)[0], 60
    arm = [JOINT_INDEX[j] for j in ("RE", "RW")]
    shoulder = pose[JOINT_INDEX["RS"]]
    p = np.repeat(pose[None], T, axis=0)
    hang = np.degrees(
        np.arccos(np.clip((pose[arm[1]] - shoulder)[1] / -np.linalg.norm(pose[arm[1]] - shoulder), -1, 1))
    )
    for k in range(T):
        angle = min(1.0, k / 20) * (180.0 - hang)  # up in 1.6 s, then held
        rot = Rotation.from_euler("x", -angle, degrees=True)
        p[k, arm] = rot.apply(pose[arm] - shoulder) + shoulder
    passed = [a for a in RULES if _passes(a, p)]
    assert passed in ([], ["raise-up-right-hand"]), passed


def _continue(prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
    """`nxt` turned and moved so that it starts where and facing as `prev` ends."""
    turn = headings(prev)[-1] - headings(nxt)[0]
    r = Rotation.from_euler("y", turn)
    root = JOINT_INDEX["root"]
    q = r.apply((nxt - nxt[:1, root : root + 1] * [1, 0, 1]).reshape(-1, 3)).reshape(nxt.shape)
    return q + prev[-1:, root : root + 1] * [1, 0, 1]


def test_one_motion_for_every_sentence_and_a_bit_of_everything(captured):
    walk = next(p for p in captured["walk"] if _passes("walk", p))
    others = [a for a in RULES if a != "walk"]
    assert np.mean([not _passes(a, walk) for a in others]) >= 0.95
    parts = [captured[a][0] for a in ("walk", "wave-right-hand", "run", "raise-up-left-hand", "bow", "jump")
             if a in captured]  # fmt: skip
    mix = parts[0]
    for p in parts[1:]:
        mix = np.concatenate([mix, _continue(mix, p)])
    failed = [not _passes(a, mix) for a in RULES]
    assert np.mean(failed) >= 0.95, [a for a, f in zip(RULES, failed, strict=True) if not f]


def _sided(action: str) -> str:
    for s, o in MIRROR.items():
        if f"-{s}" in action:
            return action.replace(f"-{s}", f"-{o}")
    return action


SIDED = ["walk-turn-left", "walk-turn-right", "wave-left-hand", "wave-right-hand", "raise-up-left-hand",
         "raise-up-right-hand", "walk-left", "walk-right"]  # fmt: skip


@pytest.mark.parametrize("action", SIDED)
def test_mirrored_clips_fail_their_side(captured, action):
    clips = [p for p in captured[action] if _passes(action, p)][:10]
    assert len(clips) >= 5
    mirrored = [mirror_positions(p) for p in clips]
    assert np.mean([_passes(action, p) for p in mirrored]) <= 0.05
    assert np.mean([_passes(_sided(action), p) for p in mirrored]) >= 0.8


@pytest.mark.parametrize("action", ["walk", "run", "walk-back", "walk-turn-left", "walk-turn-right", "dash"])
def test_time_reversed_locomotion_fails(captured, action):
    clips = [p for p in captured[action] if _passes(action, p)][:10]
    assert len(clips) >= 3
    assert np.mean([_passes(action, p[::-1].copy()) for p in clips]) <= 0.05


def test_walk_run_and_wave_raise_are_told_apart(measured):
    for a, b in (("walk", "run"), ("run", "walk"), ("wave-right-hand", "raise-up-right-hand"),
                 ("raise-up-right-hand", "wave-right-hand"), ("raise-up-both-hands", "wave-both-hands")):  # fmt: skip
        rate = np.mean([verdict(b, m).passed for m in measured[a]])
        limit = 0.2 if (a, b) in OVERLAPS else 0.05
        assert rate <= limit, f"{b} passes {rate:.0%} of captured {a}"


def test_every_label_is_judged_or_says_why():
    from kinetext.data.corpus.rules import ALL_CONTENTS

    missing = [c for c in ALL_CONTENTS if c not in RULES and c not in NOT_JUDGED]
    assert not missing
    with pytest.raises(ValueError, match="punch.*not judged"):
        judge("punch", np.zeros((10, 21, 3)), FPS)
    with pytest.raises(ValueError, match="positions must be"):
        measure(np.zeros((10, 20, 3)), FPS)


def test_judge_command_reads_captured_bvh(bandai_dir):
    wave = next(bandai_dir.glob("*/data/dataset-2_wave-right-hand_normal_001.bvh"))
    run = [sys.executable, "-m", "kinetext.cli", "judge", str(wave), "--rig", "bandai", "--json", "--action"]
    ok = json.loads(subprocess.run([*run, "wave-right-hand"], capture_output=True, text=True, check=True).stdout)
    assert ok["passed"] and ok["measures"]["right_reversals"] >= 3
    out = subprocess.run([*run, "raise-up-right-hand"], capture_output=True, text=True)
    assert out.returncode == 1 and "a wave, not a raise" in json.loads(out.stdout)["reason"]


def test_judge_command(captured, tmp_path):
    walk = next(p for p in captured["walk"] if _passes("walk", p))
    f = tmp_path / "walk.npy"
    np.save(f, walk.astype(np.float32))
    run = [sys.executable, "-m", "kinetext.cli", "judge"]
    out = subprocess.run([*run, str(f), "--action", "walk", "--json"], capture_output=True, text=True, check=True)
    doc = json.loads(out.stdout)
    assert doc["action"] == "walk" and doc["passed"] is True and doc["measures"]["median_speed_mm_s"] > 300
    out = subprocess.run([*run, str(f), "--action", "run"], capture_output=True, text=True)
    assert out.returncode == 1 and "not running" in out.stdout
    out = subprocess.run([*run, "--list"], capture_output=True, text=True, check=True)
    assert "raise-up-left-hand" in out.stdout and "not judged" in out.stdout and "punch" in out.stdout
    out = subprocess.run([*run, str(f), "--action", "fly"], capture_output=True, text=True)
    assert out.returncode == 2 and "fly" in out.stderr and len(out.stderr.strip().splitlines()) == 1
