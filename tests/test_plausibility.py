"""Plausibility metrics, the rigid-body fit, planted feet, and every format agreeing on a fitted motion."""

from __future__ import annotations

import numpy as np
import pytest
from blender_run import bvh_in_blender, y_up_mm
from scipy.spatial.transform import Rotation

from kinetext.evaluation import plausibility as pl
from kinetext.io.bvh_write import write_bvh
from kinetext.motion.fit import FitConfig, fit_motion
from kinetext.motion.foot_lock import FootLockConfig, detect_contacts, plant_feet
from kinetext.motion.skeleton_fit import bone_lengths_of, fit_limbs, fit_skeleton, two_bone_ik
from kinetext.skeleton import JOINT_NAMES, PARENTS

FPS = 12.5
OFFSETS = {  # a standing body (mm), facing +z, left = +x
    "BP": (0, 150, -10), "BT": (0, 120, 0), "BLN": (0, 200, 10), "BUN": (0, 100, 10),
    "LS": (170, -20, -10), "LE": (0, -280, 0), "LW": (0, -250, 30),
    "RS": (-170, -20, -10), "RE": (0, -280, 0), "RW": (0, -250, 30),
    "LH": (90, -60, 0), "LK": (0, -420, 10), "LA": (0, -400, -20), "LMrot": (0, -70, 120), "LF": (0, -25, 60),
    "RH": (-90, -60, 0), "RK": (0, -420, 10), "RA": (0, -400, -20), "RMrot": (0, -70, 120), "RF": (0, -25, 60),
}  # fmt: skip


def rigid_clip(frames: int = 60, seed: int = 0, offsets: dict = OFFSETS) -> np.ndarray:
    """A rigid body whose every joint swings smoothly (forward kinematics of code-made rotations), walking +z."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / FPS
    amp = rng.uniform(0.05, 0.4, (21, 3))
    freq = rng.uniform(0.3, 1.2, (21, 3))
    rot = [Rotation.from_rotvec(amp[j] * np.sin(2 * np.pi * freq[j] * t[:, None])) for j in range(21)]
    glob = [rot[0]]
    p = np.zeros((frames, 21, 3))
    p[:, 0] = np.stack([0 * t, 0 * t + 950.0, 600.0 * t], axis=-1)
    for j in range(1, 21):
        glob.append(glob[PARENTS[j]] * rot[j])
        p[:, j] = p[:, PARENTS[j]] + glob[PARENTS[j]].apply(np.asarray(offsets[JOINT_NAMES[j]], float))
    p[..., 1] -= p[..., 1].min() - 1.0
    return p


def stretch(p: np.ndarray, amount: float = 0.25, seed: int = 1) -> np.ndarray:
    """Every bone scaled by its own smooth factor in (1 - amount, 1 + amount), directions kept (a rubber body)."""
    rng = np.random.default_rng(seed)
    t = np.arange(len(p))[:, None]
    factor = 1.0 + amount * np.sin(t / 5.0 + rng.uniform(0, 6, (1, 20)))
    out = p.copy()
    for j in range(1, 21):
        out[:, j] = out[:, PARENTS[j]] + factor[:, j - 1, None] * (p[:, j] - p[:, PARENTS[j]])
    return out


def test_metrics_on_known_motions():
    p = rigid_clip()
    assert pl.bone_variation(p).max() < 1e-6
    rubber = stretch(p, 0.1)
    lengths = pl.bone_lengths(p)[0]
    assert pl.bone_variation(rubber).max() == pytest.approx(0.2 * lengths.max(), rel=0.1)
    # a toe on the floor sliding at 1 m/s skates in every step; at 0.1 m/s it does not
    still = np.zeros((30, 21, 3))
    still[:, :, 1] = 500.0
    still[:, [15, 20], 1] = 10.0
    fast = still.copy()
    fast[:, 15, 0] = np.arange(30) * 1000.0 / FPS
    slow = still.copy()
    slow[:, 15, 0] = np.arange(30) * 100.0 / FPS
    sk = pl.foot_skating(fast, FPS)
    assert sk["skate_ratio"] == pytest.approx(1.0) and sk["skate_contact_share"] == pytest.approx(0.5)
    assert np.median(sk["slides_mm"][sk["slides_mm"] > 0]) == pytest.approx(1000.0 / FPS)
    assert pl.foot_skating(slow, FPS)["skate_ratio"] == 0.0
    # the floor: a body sunk 30 mm, then lifted 200 mm
    sunk = still.copy()
    sunk[..., 1] -= 40.0
    assert pl.floor_contact(sunk)["penetration_mm"] == pytest.approx(30.0)
    lifted = still.copy()
    lifted[..., 1] += 200.0
    assert pl.floor_contact(lifted)["float_share"] == 1.0 and pl.floor_contact(still)["float_share"] == 0.0
    # acceleration of a uniformly accelerated body: 2 m/s² everywhere, jerk 0
    accel = still.copy()
    accel[..., 2] += (0.5 * 2000.0 * (np.arange(30) / FPS) ** 2)[:, None]
    a, j = pl.derivatives(accel, FPS)
    assert np.allclose(a, 2.0) and np.allclose(j, 0.0, atol=1e-9)
    s = pl.summarise([p, rubber], FPS)
    assert s["clips"] == 2 and s["bone_var_worst"] == pytest.approx(pl.bone_variation(rubber).max())
    t = pl.plausibility_table("x", "t", {"Ground truth": pl.summarise([p], FPS), "Model": s})
    assert t.rows[0][0] == "Ground truth" and len(t.columns) == len(pl.COLUMNS) + 1
    with pytest.raises(ValueError, match="frames, 21, 3"):
        pl.summarise([np.zeros((4, 20, 3))], FPS)


def test_a_stretched_clip_comes_out_rigid():
    p = rigid_clip()
    lengths = bone_lengths_of(p[0])
    rubber = stretch(p, 0.25)
    fitted = fit_skeleton(rubber, lengths)
    assert pl.bone_variation(fitted).max() < 1e-3
    assert np.allclose(pl.bone_lengths(fitted), lengths, atol=1e-3)
    assert np.array_equal(fitted[:, 0], rubber[:, 0].astype(np.float32))
    # the fit moves joints less than the rubber body is off the rigid one, and gets the rigid one back closely
    err_rubber = np.linalg.norm(rubber - p, axis=-1).mean()
    err_fit = np.linalg.norm(fitted - p, axis=-1).mean()
    assert err_fit < 0.6 * err_rubber  # 31 vs 59 mm here
    limbs = fit_limbs(rubber, fitted, lengths)
    assert np.allclose(pl.bone_lengths(limbs), lengths, atol=1e-3)
    full = fit_motion(rubber, lengths, FPS)
    assert np.allclose(pl.bone_lengths(full), lengths, atol=1e-3)
    # a rigid input of the same body is left where it is
    assert np.abs(fit_skeleton(p, lengths) - p).max() < 1e-3
    with pytest.raises(ValueError, match="positive"):
        fit_skeleton(p, np.zeros(20))


def test_two_bone_ik_reaches_and_keeps_lengths():
    rng = np.random.default_rng(0)
    top = rng.normal(0, 100, (50, 3))
    target = top + rng.normal(0, 300, (50, 3))
    pole = top + rng.normal(0, 300, (50, 3))
    mid, end = two_bone_ik(top, pole, target, 400.0, 380.0)
    assert np.allclose(np.linalg.norm(mid - top, axis=-1), 400.0)
    assert np.allclose(np.linalg.norm(end - mid, axis=-1), 380.0)
    reach = np.linalg.norm(target - top, axis=-1)
    ok = (reach < 779.0) & (reach > 21.0)
    assert np.abs(end - target)[ok].max() < 1e-6
    # the knee bends towards the pole
    n = np.cross(target - top, pole - top)
    assert np.abs(np.sum(n * (mid - top), axis=-1)).max() < 1e-3


def sliding_stance(frames: int = 40) -> np.ndarray:
    """A rigid body that glides +z at 0.4 m/s with both feet flat on the floor: the feet slide all the time."""
    bent = {**OFFSETS, "LK": (0, -400, 90), "LA": (0, -380, -90), "RK": (0, -400, 90), "RA": (0, -380, -90)}
    p = rigid_clip(frames, offsets=bent)
    still = np.repeat(p[:1], frames, axis=0)  # frame 0's pose (knees bent), frozen
    still[..., 2] += (400.0 * np.arange(frames) / FPS)[:, None]
    still[..., 1] -= still[:, [14, 15, 19, 20], 1].min()
    return still


def test_a_sliding_planted_foot_comes_out_planted_with_rigid_bones():
    p = sliding_stance()
    lengths = bone_lengths_of(p[0])
    assert pl.foot_skating(p, FPS)["slides_mm"].mean() > 30  # 32 mm per frame before
    contacts = detect_contacts(p, FPS)
    assert contacts.all()
    # held without steps: the feet stand still while the legs can reach
    out = plant_feet(p, lengths, FPS, config=FootLockConfig(max_offset_mm=np.inf))
    assert np.allclose(pl.bone_lengths(out), lengths, atol=1e-3)
    hip_to_ankle = np.linalg.norm(out[:, 13] - out[:, 11], axis=-1)
    reach = hip_to_ankle < lengths[11] + lengths[12] - 0.01
    steps = np.linalg.norm(np.diff(out[:, [14, 15, 19, 20]][..., [0, 2]], axis=0), axis=-1)
    assert steps[reach[1:] & reach[:-1]].max() < 0.5  # mm per frame
    assert reach[:5].all()
    # with steps (the default): the feet are held, take steps, and the slide on the floor is tiny
    stepped = fit_motion(p, lengths, FPS)
    assert np.allclose(pl.bone_lengths(stepped), lengths, atol=1e-3)
    sk = pl.foot_skating(stepped, FPS)
    assert np.median(sk["slides_mm"]) < 1.0
    assert stepped[:, [15, 20], 1].max() > 30  # the feet lifted to step
    assert np.linalg.norm(stepped[:, 0] - p[:, 0], axis=-1).max() < 1e-3  # the body's path is the model's
    # a planted foot in captured-like motion (no slide) is left alone
    planted = np.repeat(p[:1], 20, axis=0)
    assert np.abs(fit_motion(planted, lengths, FPS) - planted).max() < 1e-3


def _bvh_forward_kinematics(path) -> dict[str, np.ndarray]:
    """Joint positions (T, 3) mm of a BVH file, by the third-party `bvh` parser and hand-written FK (ZXY intrinsic):
    independent of kinetext's reader."""
    bvh = pytest.importorskip("bvh")
    mocap = bvh.Bvh(path.read_text())
    names = mocap.get_joints_names()
    t = mocap.nframes
    glob: dict[str, Rotation] = {}
    pos: dict[str, np.ndarray] = {}
    for name in names:
        chans = mocap.joint_channels(name)
        values = np.asarray(mocap.frames_joint_channels(name, chans), dtype=np.float64).reshape(t, len(chans))
        col = {c: values[:, i] for i, c in enumerate(chans)}
        local = Rotation.from_euler("ZXY", np.stack([col["Zrotation"], col["Xrotation"], col["Yrotation"]], -1), True)
        offset = np.asarray(mocap.joint_offset(name), dtype=np.float64) * 10.0
        parent = mocap.joint_parent(name)
        if parent is None:
            pos[name] = np.stack([col["Xposition"], col["Yposition"], col["Zposition"]], -1) * 10.0 + offset
            glob[name] = local
        else:
            pos[name] = pos[parent.name] + glob[parent.name].apply(np.tile(offset, (t, 1)))
            glob[name] = glob[parent.name] * local
    return pos


def test_bvh_of_a_fitted_motion_matches_its_positions(tmp_path):
    p = rigid_clip(50)
    rubber = stretch(p, 0.25)
    fitted = fit_motion(rubber, bone_lengths_of(p[0]), FPS)
    fk = _bvh_forward_kinematics(write_bvh(tmp_path / "f.bvh", fitted, FPS))
    got = np.stack([fk[n] for n in JOINT_NAMES], axis=1)
    assert np.linalg.norm(got - fitted, axis=-1).max() <= 1.0
    raw = _bvh_forward_kinematics(write_bvh(tmp_path / "r.bvh", rubber, FPS))
    assert np.linalg.norm(np.stack([raw[n] for n in JOINT_NAMES], 1) - rubber, axis=-1).max() > 20.0  # unfitted


def test_blender_imports_a_fitted_motion(tmp_path):
    """Debian's Blender, headless (tests/blender_run.py), shows a fitted motion's BVH where its positions are."""
    fitted = fit_motion(stretch(rigid_clip(30), 0.25), bone_lengths_of(rigid_clip(1)[0]), FPS)
    path = write_bvh(tmp_path / "f.bvh", fitted, FPS)
    frames = (0, 13, 29)
    blender = bvh_in_blender(path, frames, tmp_path / "blender")
    assert blender.result == ["FINISHED"]
    assert blender.fps == pytest.approx(FPS, rel=1e-6)
    got = y_up_mm(blender.heads)
    for k, t in enumerate(frames):
        assert np.linalg.norm(got[k] - fitted[t], axis=-1).max() < 1.0, t


def test_fit_config_switches():
    p = sliding_stance(20)
    lengths = bone_lengths_of(p[0])
    rigid_only = fit_motion(p, lengths, FPS, FitConfig(limbs=False, feet=False))
    assert np.allclose(rigid_only, fit_skeleton(p, lengths))
    assert not np.allclose(fit_motion(p, lengths, FPS), rigid_only)


def test_training_body_is_the_median_of_the_training_bones():
    from kinetext.training.body import training_body

    class Store:
        def __init__(self, clips):
            self.clips = clips

        def split(self, name):
            return list(range(len(self.clips))) if name == "train" else []

        def clip_positions(self, i):
            return self.clips[i]

    p = rigid_clip(30)
    body = training_body(Store([p, stretch(p, 0.01)]))
    assert np.allclose(body["bone_lengths_mm"], bone_lengths_of(p[0]), atol=2.0)
    assert "train" in body["source"]
    assert training_body(Store([np.zeros((10, 21, 3))])) is None  # no bones: generation falls back to the pose


def test_body_of_action_skating_is_height_based():
    """A toe on the floor that slides counts as skating (velocity-based contact labels would call it no contact);
    a planted one does not; a lifted, moving one is not on the floor."""
    from kinetext.evaluation.plausibility import TOES, body_of_action

    T, fps = 50, 12.5
    p = np.zeros((T, 21, 3))
    p[:, :, 1] = np.linspace(0, 1700, 21)[None]  # every joint above the floor but the toes
    p[:, list(TOES), 1] = 10.0
    assert body_of_action(p, fps)["skate"] == 0.0
    slide = p.copy()
    slide[:, TOES[0], 0] = 1000.0 * np.arange(T) / fps  # 1 m/s along the floor
    assert body_of_action(slide, fps)["skate"] == 0.5  # one of the two toes, every step
    lifted = slide.copy()
    lifted[:, TOES[0], 1] = 200.0
    b = body_of_action(lifted, fps)
    assert b["skate"] == 0.0 and b["toe_p95_mm"] == 200.0 and b["float_mm"] == 0.0
