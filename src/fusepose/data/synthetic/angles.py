"""Joint-angle trajectories of the procedural motion kinds, inside stated human joint limits.

A pose is a set of named degrees of freedom (radians), one ``(T,)`` trajectory each; for the
limbs the name starts with the side, ``r_`` or ``l_``. Sign conventions (anatomical, the same for
both sides; :mod:`fusepose.data.synthetic.motion` turns them into rotations):

- ``spine_*``, ``chest_*``, ``neck_*``: lumbar, thoracic and head segments; ``flex`` forward
  bend, ``lat`` lateral bend to the right, ``rot`` axial rotation to the left.
- ``pelvis_pitch`` forward tilt, ``pelvis_roll`` roll to the right (heading and position are the
  root path's).
- ``clav_elev``: shoulder shrug. ``sho_flex``: arm forward/up from hanging (0) to overhead (170);
  ``sho_abd``: arm sideways from hanging (0) through the T-pose (90) to overhead (170);
  ``sho_hadd``: horizontal adduction, the arm swung across the front of the chest;
  ``sho_twist``: internal rotation of the upper arm about its own axis.
- ``elb_flex``: elbow flexion (0 straight); ``elb_twist``: forearm pronation.
- ``hip_flex``: thigh forward; ``hip_abd``: thigh outward; ``hip_twist``: internal rotation of
  the thigh about its own axis. ``knee_flex``: knee flexion (0 straight, only positive: the knee
  never hyperextends); ``knee_twist``: tibial internal rotation.

The twists of the upper arms, forearms, thighs and calves are moving trajectories on purpose:
the paper's KineFuse takes the twist of the limb bones from the IMUs, which vision cannot see.
"""

from __future__ import annotations

import math

import torch

from fusepose.data.synthetic._signals import Signals, bump, soft_clamp

#: Joint limits in degrees, ``name -> (low, high)`` (limb entries apply to both sides).
JOINT_LIMITS_DEG: dict[str, tuple[float, float]] = {
    "pelvis_pitch": (-15.0, 45.0), "pelvis_roll": (-15.0, 15.0),
    "spine_flex": (-20.0, 60.0), "spine_lat": (-25.0, 25.0), "spine_rot": (-30.0, 30.0),
    "chest_flex": (-15.0, 35.0), "chest_lat": (-15.0, 15.0), "chest_rot": (-25.0, 25.0),
    "neck_flex": (-40.0, 50.0), "neck_lat": (-30.0, 30.0), "neck_rot": (-60.0, 60.0),
    "clav_elev": (-10.0, 25.0),
    "sho_flex": (-50.0, 170.0), "sho_abd": (0.0, 170.0), "sho_hadd": (-30.0, 60.0),
    "sho_twist": (-60.0, 60.0),
    "elb_flex": (0.0, 150.0), "elb_twist": (-80.0, 80.0),
    "hip_flex": (-20.0, 120.0), "hip_abd": (-25.0, 45.0), "hip_twist": (-40.0, 40.0),
    "knee_flex": (0.0, 150.0), "knee_twist": (-15.0, 15.0),
}
_LIMB = ("clav_elev", "sho_flex", "sho_abd", "sho_hadd", "sho_twist", "elb_flex", "elb_twist",
         "hip_flex", "hip_abd", "hip_twist", "knee_flex", "knee_twist")
#: Every degree of freedom a pose holds.
DOF_NAMES: tuple[str, ...] = tuple(
    [n for n in JOINT_LIMITS_DEG if n not in _LIMB] + [f"{s}_{n}" for s in "rl" for n in _LIMB]
)
SIDES = {"r": 0.0, "l": math.pi}  # gait phase offset of each side
_MARGIN_DEG = 5.0


def limits_of(dof: str) -> tuple[float, float]:
    """``(low, high)`` in radians of a degree of freedom such as ``"r_knee_flex"``."""
    base = dof[2:] if dof[:2] in ("r_", "l_") else dof
    lo, hi = JOINT_LIMITS_DEG[base]
    return math.radians(lo), math.radians(hi)


def _deg(x: float | torch.Tensor) -> float | torch.Tensor:
    return x * (math.pi / 180.0)


class _Pose(dict):
    """Accumulates degree-of-freedom offsets in degrees; missing entries are 0."""

    def add(self, name: str, value: torch.Tensor | float) -> None:
        self[name] = self.get(name, 0.0) + value


def _gait(pose: _Pose, phase: torch.Tensor, amp: torch.Tensor, run: float) -> None:
    """Add a gait cycle: ``phase`` ``(T,)`` rad of the right leg (heel strike at 0), ``amp``
    ``(T,)`` in ``[0, 1]`` (0 standing), ``run`` 0 for walking, 1 for running (blends)."""
    w = 1.0 - run
    for side, off in SIDES.items():
        ph = phase + off
        pose.add(f"{side}_hip_flex", amp * ((8 * w + 22 * run) + (20 * w + 32 * run) * torch.cos(ph)))
        knee = (3 * w + 15 * run) + (14 * w + 28 * run) * bump(ph - 0.3 * math.pi, 4.0)
        knee = knee + (57 * w + 85 * run) * bump(ph - 1.45 * math.pi, 3.0)
        pose.add(f"{side}_knee_flex", amp * knee + (1 - amp) * 4.0)
        pose.add(f"{side}_hip_abd", amp * (2.0 + 3.0 * torch.cos(ph + 0.5 * math.pi)))
        pose.add(f"{side}_hip_twist", amp * 6.0 * torch.cos(ph))
        pose.add(f"{side}_knee_twist", amp * 6.0 * bump(ph - 1.45 * math.pi, 2.0))
        pose.add(f"{side}_sho_flex", amp * ((5 * w + 15 * run) - (18 * w + 35 * run) * torch.cos(ph)))
        pose.add(f"{side}_elb_flex", amp * ((15 * w + 80 * run) + (12 * w + 15 * run) * (1 - torch.cos(ph)) / 2))
        pose.add(f"{side}_sho_twist", amp * 8.0 * torch.cos(ph))
    pose.add("pelvis_pitch", amp * (3 * w + 12 * run + 2.0 * torch.cos(2 * phase)))
    pose.add("pelvis_roll", amp * 4.0 * torch.sin(2 * phase))
    pose.add("chest_rot", amp * (6 * w + 12 * run) * torch.cos(phase))
    pose.add("spine_flex", amp * 8 * run)


def _idle(pose: _Pose, s: Signals, scale: float) -> None:
    """A standing base pose with slow sway, arms hanging, and moving limb twists (degrees)."""
    for side in SIDES:
        pose.add(f"{side}_sho_abd", 10.0 + 4.0 * scale * s.noise(0.1, 0.5)[0])
        pose.add(f"{side}_sho_flex", 3.0 * scale * s.noise(0.1, 0.5)[0])
        pose.add(f"{side}_sho_twist", 15.0 * scale * s.noise(0.05, 0.4)[0])
        pose.add(f"{side}_elb_flex", 12.0 + 6.0 * scale * s.noise(0.1, 0.5)[0])
        pose.add(f"{side}_elb_twist", 10.0 + 25.0 * scale * s.noise(0.05, 0.4)[0])
        pose.add(f"{side}_hip_twist", float(s.uniform(-3.0, 8.0)) + 10.0 * scale * s.noise(0.05, 0.4)[0])
        pose.add(f"{side}_hip_abd", 3.0 + 2.0 * scale * s.noise(0.05, 0.3)[0])
        pose.add(f"{side}_knee_flex", 3.0 * scale * (1.0 + s.noise(0.05, 0.3)[0]))
        pose.add(f"{side}_knee_twist", 4.0 * scale * s.noise(0.05, 0.3)[0])
        pose.add(f"{side}_clav_elev", 3.0 * scale * s.noise(0.05, 0.3)[0])
    for seg, amp in (("spine", 4.0), ("chest", 3.0), ("neck", 12.0)):
        for dof in ("flex", "lat", "rot"):
            pose.add(f"{seg}_{dof}", amp * scale * s.noise(0.05, 0.4)[0])


def _mix(pose: _Pose, weights: torch.Tensor, modes: list[dict[str, torch.Tensor | float]]) -> None:
    """Add ``sum_m weights[m] * modes[m]`` (mode 0 is idle and must be empty)."""
    for w, mode in zip(weights[1:], modes, strict=True):
        for name, value in mode.items():
            pose.add(name, w * value)


def _acting_modes(s: Signals, big: bool) -> list[dict[str, torch.Tensor | float]]:
    """Actions (degree offsets over the idle pose); ``big`` adds the freestyle repertoire."""
    def nz(a: float, lo: float = 0.1, hi: float = 0.5) -> torch.Tensor:
        return a * s.noise(lo, hi)[0]

    def gesture(side: str) -> dict[str, torch.Tensor | float]:
        return {f"{side}_sho_flex": 55 + nz(30), f"{side}_sho_abd": 25 + nz(20),
                f"{side}_sho_hadd": 10 + nz(15), f"{side}_elb_flex": 60 + nz(35, 0.2, 0.8),
                f"{side}_sho_twist": nz(25), f"{side}_elb_twist": nz(30), "neck_rot": nz(20)}

    crouch = {"r_hip_flex": 75 + nz(10), "l_hip_flex": 75 + nz(10), "r_knee_flex": 95 + nz(10),
              "l_knee_flex": 95 + nz(10), "pelvis_pitch": 20.0, "spine_flex": 15.0,
              "r_sho_flex": 35 + nz(15), "l_sho_flex": 35 + nz(15), "neck_flex": -15.0}
    both = {**gesture("r"), **{k: v for k, v in gesture("l").items() if k.startswith("l_")}}
    modes = [gesture("r"), gesture("l"), both, crouch]
    if big:
        bend = {"spine_flex": 45 + nz(10), "chest_flex": 20 + nz(8), "pelvis_pitch": 25.0,
                "r_hip_flex": 35.0, "l_hip_flex": 35.0, "r_sho_flex": 60 + nz(20),
                "l_sho_flex": 60 + nz(20), "neck_flex": -20.0, "spine_rot": nz(20)}
        overhead = {f"{sd}_{k}": v for sd in "rl" for k, v in
                    (("sho_abd", 150 + nz(12)), ("elb_flex", 15 + nz(10)), ("sho_twist", nz(30)))}
        overhead.update({"chest_flex": -10.0, "neck_flex": -20.0})
        one_up = {"r_sho_flex": 160 + nz(8), "r_elb_flex": 10.0, "r_sho_twist": nz(30),
                  "spine_lat": -15 + nz(5), "l_sho_abd": 30 + nz(15)}
        cross = {f"{sd}_{k}": v for sd in "rl" for k, v in
                 (("sho_flex", 40 + nz(6)), ("sho_hadd", 25 + nz(5)), ("sho_abd", 5.0),
                  ("elb_flex", 100 + nz(8)), ("sho_twist", 50 + nz(4)), ("elb_twist", nz(20)))}
        kick = {"r_hip_flex": 70 + nz(20, 0.3, 1.0), "r_knee_flex": 40 + nz(30, 0.3, 1.0),
                "l_knee_flex": 15.0, "r_hip_twist": nz(15), "pelvis_pitch": -5.0,
                "l_sho_flex": 40.0, "r_sho_abd": 40.0}
        lunge = {"l_hip_flex": 80.0, "l_knee_flex": 90.0, "r_hip_flex": -15.0,
                 "r_knee_flex": 60.0, "pelvis_pitch": 10.0, "spine_rot": nz(25),
                 "r_sho_abd": 70 + nz(15), "l_sho_abd": 70 + nz(15)}
        twist = {"spine_rot": 25 + nz(10), "chest_rot": 20 + nz(8), "neck_rot": 30 + nz(20),
                 "r_sho_abd": 60 + nz(20), "l_sho_abd": 60 + nz(20), "r_elb_flex": 70.0,
                 "l_elb_flex": 70.0}
        modes += [bend, overhead, one_up, cross, kick, lunge, twist]
    return modes


def joint_angles(
    kind: str, s: Signals, speed: torch.Tensor, stride_rate: torch.Tensor
) -> dict[str, torch.Tensor]:
    """Trajectories ``name -> (T,)`` radians of every degree of freedom of :data:`DOF_NAMES`.

    Args:
        kind: ``"walking"``, ``"running"``, ``"acting"`` or ``"freestyle"``.
        s: the seeded signal source over the frame times.
        speed: ``(T,)`` ground speed of the root in mm/s (drives the gait amplitude of the acting
            kinds, so a subject that moves steps).
        stride_rate: ``(T,)`` strides per second (one stride = two steps).
    """
    pose = _Pose()
    phase = 2.0 * math.pi * s.integrate(stride_rate) + float(s.uniform(0.0, 2.0 * math.pi))
    if kind in ("walking", "running"):
        _idle(pose, s, scale=0.4)
        amp = torch.ones_like(speed)
        _gait(pose, phase, amp, run=1.0 if kind == "running" else 0.0)
        for side in SIDES:
            pose.add(f"{side}_elb_twist", 20.0 * s.noise(0.1, 0.4)[0])
    elif kind in ("acting", "freestyle"):
        big = kind == "freestyle"
        _idle(pose, s, scale=1.5 if big else 1.0)
        amp = (speed / 700.0).clamp(0.0, 1.0) ** 2 * 0.7
        _gait(pose, phase, amp, run=0.0)
        modes = _acting_modes(s, big)
        weights = s.schedule(len(modes) + 1, (2.0, 5.0) if big else (2.0, 6.0), ramp_s=1.2,
                             rest_between=not big)
        _mix(pose, weights, modes)
    else:
        raise ValueError(f"unknown motion kind {kind!r}; choose one of {list(KINDS)}")
    out = {}
    for name in DOF_NAMES:
        value = pose.get(name, 0.0)
        value = torch.as_tensor(value, dtype=torch.float64).expand_as(speed)
        lo, hi = limits_of(name)
        out[name] = soft_clamp(_deg(value), lo, hi, math.radians(_MARGIN_DEG))
    return out


KINDS = ("walking", "running", "acting", "freestyle")
