"""Sanity checks on a clip of global positions (mm, y-up, floor at y = 0): each returns measurements and,
when it fails, a one-line reason. `prepare` reports every failing clip; none is dropped silently."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kinetext.skeleton import FEET, KIT


@dataclass(frozen=True)
class CheckConfig:
    max_bone_variation: float = 0.05  # (max - min) / median length of every bone over the clip
    # The KIT tree hangs the shoulders (LS, RS) off the lower neck, but the captured bodies (Bandai, MMM) have a
    # clavicle joint in between, so that distance changes when the shoulders shrug: a looser bound there.
    nonrigid_joints: tuple[str, ...] = ("LS", "RS")
    max_nonrigid_variation: float = 0.35
    bone_variation_floor_mm: float = 5.0  # variations under this many mm always pass (short virtual bones)
    max_median_foot_height_mm: float = 150.0  # the lowest foot joint, median over frames, above the floor
    max_root_speed_mm_s: float = 12_000.0  # faster than a sprinter: implausible
    max_joint_speed_mm_s: float = 40_000.0  # a hand or foot whipping faster than this is a capture glitch
    min_frames: int = 2


@dataclass
class CheckResult:
    ok: bool
    reasons: list[str] = field(default_factory=list)
    measurements: dict[str, float] = field(default_factory=dict)

    @property
    def reason(self) -> str:
        return "; ".join(self.reasons)


def check_motion(positions: np.ndarray, fps: float, config: CheckConfig | None = None) -> CheckResult:
    """Run every check on (T, 21, 3) positions at fps; all failures are listed, not only the first."""
    cfg = config or CheckConfig()
    p = np.asarray(positions, dtype=np.float64)
    reasons: list[str] = []
    m: dict[str, float] = {"frames": float(len(p)), "seconds": len(p) / fps}
    if not np.isfinite(p).all():
        t = int(np.argwhere(~np.isfinite(p))[0, 0])
        return CheckResult(False, [f"non-finite position at frame {t}"], m)
    if len(p) < cfg.min_frames:
        return CheckResult(False, [f"only {len(p)} frames (need {cfg.min_frames})"], m)

    lengths = KIT.bone_lengths(p)  # (T, 20)
    median = np.median(lengths, axis=0)
    spread = lengths.max(axis=0) - lengths.min(axis=0)
    rel = spread / np.maximum(median, 1e-6)
    limit = np.array([cfg.max_nonrigid_variation if n in cfg.nonrigid_joints else cfg.max_bone_variation
                      for n in KIT.names[1:]])  # fmt: skip
    over = np.where(spread > cfg.bone_variation_floor_mm, rel / limit, 0.0)
    bad = over > 1.0
    worst = int(np.argmax(over))
    rigid = np.array([n not in cfg.nonrigid_joints for n in KIT.names[1:]])
    m["max_bone_variation"] = float(np.where(spread > cfg.bone_variation_floor_mm, rel, 0.0)[rigid].max())
    if bad.any():
        name = KIT.names[worst + 1]
        reasons.append(
            f"bone to {name} varies by {spread[worst]:.0f} mm ({100 * rel[worst]:.0f}% of {median[worst]:.0f} mm)"
        )

    foot = p[:, list(FEET), 1].min(axis=1)
    m["median_foot_height_mm"] = float(np.median(foot))
    m["min_foot_height_mm"] = float(foot.min())
    if m["median_foot_height_mm"] > cfg.max_median_foot_height_mm:
        reasons.append(f"feet far from the floor (median lowest foot {m['median_foot_height_mm']:.0f} mm)")

    root_v = np.linalg.norm(np.diff(p[:, 0, [0, 2]], axis=0), axis=-1) * fps
    joint_v = np.linalg.norm(np.diff(p, axis=0), axis=-1) * fps
    m["mean_root_speed_mm_s"] = float(root_v.mean())
    m["max_root_speed_mm_s"] = float(root_v.max())
    m["max_joint_speed_mm_s"] = float(joint_v.max())
    if m["max_root_speed_mm_s"] > cfg.max_root_speed_mm_s:
        t = int(np.argmax(root_v))
        reasons.append(f"root moves at {m['max_root_speed_mm_s'] / 1000:.1f} m/s at frame {t}")
    if m["max_joint_speed_mm_s"] > cfg.max_joint_speed_mm_s:
        t, j = np.unravel_index(int(np.argmax(joint_v)), joint_v.shape)
        reasons.append(f"joint {KIT.names[j]} moves at {m['max_joint_speed_mm_s'] / 1000:.1f} m/s at frame {t}")
    return CheckResult(not reasons, reasons, m)
