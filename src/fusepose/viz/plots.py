"""The report's figures, after the paper's Fig. 4-7, as matplotlib :class:`~matplotlib.figure.Figure`
objects (no pyplot state, so they render with Agg anywhere, also without a display).

- :func:`plot_joint_improvements` (Fig. 5): error reduction against the baseline per IMU-related
  joint, for the joints not related to IMUs ("Others") and for all joints, one bar per fusion.
- :func:`plot_bone_angles` (Fig. 4): angles between the vision, IMU and ground-truth bone vectors of
  one IMU bone along a sequence, with the screening threshold.
- :func:`plot_skeletons` (Fig. 6): each method's pose against the ground truth on the frames where
  the baseline errs most, projected into camera views (or orthographic views without cameras).
- :func:`plot_bone_lengths` (Fig. 7): limb bone lengths along a sequence per method and ground truth.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from matplotlib.figure import Figure

from fusepose.evaluation import ExperimentResult, SequenceResult
from fusepose.imu import imu_bone_vectors, resolve_imu_joints
from fusepose.metrics import per_joint_error
from fusepose.rotations import vector_angle
from fusepose.viz.tables import joint_label, method_label

#: Colours per method (fusions as in the paper's Fig. 5: NF blue, KF orange, ADF green).
METHOD_COLORS = {
    "baseline": "tab:red",
    "naivefuse": "tab:blue",
    "kinefuse": "tab:orange",
    "adadeepfuse": "tab:green",
}
GT_COLOR = "black"
_EXTRA_COLORS = ("tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def method_color(method: str, methods: tuple[str, ...] = ()) -> str:
    """The colour of ``method`` in every figure."""
    if method in METHOD_COLORS:
        return METHOD_COLORS[method]
    extra = [m for m in methods if m not in METHOD_COLORS]
    return _EXTRA_COLORS[extra.index(method) % len(_EXTRA_COLORS)] if method in extra else "gray"


def _pct(base: float, value: float) -> float:
    return 100.0 * (base - value) / base if base and math.isfinite(base) else math.nan


def plot_joint_improvements(result: ExperimentResult, metrics: dict) -> Figure:
    """Fig. 5: error reduction (% of the baseline's error) per IMU-related joint, "Others" (joints
    not related to IMUs, root excluded) and all joints, one bar per fusion method."""
    fused = [m for m in metrics["methods"] if m != "baseline" and m in metrics]
    base = metrics["baseline"]
    names = result.skeleton.names
    groups = [joint_label(names[j]) for j in result.imu_related] + ["Others", "All joints"]
    fig = Figure(figsize=(max(7.0, 0.85 * len(groups) + 2), 4.2), layout="constrained")
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(fused))
    for i, m in enumerate(fused):
        vals = [_pct(base["per_joint"][names[j]], metrics[m]["per_joint"][names[j]])
                for j in result.imu_related]
        vals += [_pct(base["others_mm"], metrics[m]["others_mm"]),
                 _pct(base["mpjpe_mm"], metrics[m]["mpjpe_mm"])]
        xs = [g + (i - (len(fused) - 1) / 2) * width for g in range(len(groups))]
        bars = ax.bar(xs, vals, width, label=method_label(m), color=method_color(m, tuple(fused)))
        for rect, v in zip(bars.patches[-2:], vals[-2:], strict=True):  # Others, All: labelled
            if math.isfinite(v):
                ax.annotate(f"{v:.1f}", (rect.get_x() + rect.get_width() / 2, v), fontsize=7,
                            ha="center", va="bottom" if v >= 0 else "top",
                            xytext=(0, 2 if v >= 0 else -2), textcoords="offset points")
    ax.axhline(0.0, color="0.3", lw=0.8)
    ax.axvline(len(groups) - 2.5, color="0.6", lw=0.8, ls="--")
    ax.set_xticks(range(len(groups)), groups, rotation=30, ha="right")
    ax.set_ylabel("error reduction vs AlgTri baseline (%)")
    ax.set_title("Per-joint improvement over the baseline (IMU-related joints | others, all)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(frameon=False)
    return fig


def _sequence(result: ExperimentResult, sequence: int | None, joint: int | None = None) -> int:
    """Index of ``sequence``, or the one where the baseline errs most (at ``joint`` if given)."""
    if sequence is not None:
        if not 0 <= sequence < len(result.sequences):
            raise ValueError(f"sequence must be in [0, {len(result.sequences)}), got {sequence}")
        return sequence
    scores = []
    for s in result.sequences:
        if "baseline" not in s.poses:
            scores.append(-math.inf)
            continue
        e = per_joint_error(s.poses["baseline"].double(), s.gt.double())
        scores.append(float(torch.nanmean(e if joint is None else e[:, joint])))
    return max(range(len(scores)), key=scores.__getitem__)


def _seq_name(seq: SequenceResult) -> str:
    """``S1/W2``, or the clip's name alone when it is its subject's; then the part, if any."""
    name = seq.name if seq.subject == seq.name else f"{seq.subject}/{seq.name}"
    return f"{name}, {seq.part}" if seq.part else name


def _seq_title(seq: SequenceResult) -> str:
    return f"{_seq_name(seq)} ({'seen' if seq.seen else 'unseen'} subject)"


def bone_angles(result: ExperimentResult, seq: SequenceResult, joint: int) -> dict[str, torch.Tensor]:
    """Angles (radians) between the bone vectors of IMU bone ``joint`` along ``seq``.

    Vision is the baseline pose's bone, IMU is ``G_j^imu r_j`` (:func:`fusepose.imu.imu_bone_vectors`),
    GT the ground truth's bone. Returns ``{"vision-imu", "vision-gt", "imu-gt"}`` -> ``(T,)``.
    """
    if joint not in result.imu_joints:
        raise ValueError(f"joint {result.skeleton.names[joint]!r} carries no IMU in this result")
    k = result.imu_joints.index(joint)
    sk = result.skeleton
    vis = sk.bone_vectors(seq.poses["baseline"].double())[:, joint]
    gt = sk.bone_vectors(seq.gt.double())[:, joint]
    imu = imu_bone_vectors(seq.imu_rotations.double(), seq.rest_pose.double(), sk, result.imu_joints)[:, k]
    return {
        "vision-imu": vector_angle(vis, imu),
        "vision-gt": vector_angle(vis, gt),
        "imu-gt": vector_angle(imu, gt),
    }


def plot_bone_angles(
    result: ExperimentResult,
    bone: str | int = "right_forearm",
    sequence: int | None = None,
    threshold: float = 0.25,
) -> Figure:
    """Fig. 4: angle(vision, IMU), angle(vision, GT), angle(IMU, GT) of one IMU bone in degrees
    along a sequence (default: where the baseline errs most at that bone's end joint), the
    threshold ``threshold`` (radians) and the frames it screens shaded."""
    (joint,) = resolve_imu_joints(result.skeleton, [bone])
    seq = result.sequences[_sequence(result, sequence, joint)]
    angles = {k: torch.rad2deg(v).numpy() for k, v in bone_angles(result, seq, joint).items()}
    t = (torch.arange(seq.gt.shape[0], dtype=torch.float64) / seq.fps).numpy()
    fig = Figure(figsize=(10.0, 4.2), layout="constrained")
    ax = fig.add_subplot()
    screened = angles["vision-imu"] > math.degrees(threshold)
    ax.fill_between(t, 0, 1, where=screened, transform=ax.get_xaxis_transform(), color="0.85",
                    step="mid", label=f"screened: IMU used ({100 * screened.mean():.0f}% of frames)")
    styles = {"vision-imu": ("angle(vision, IMU)", "tab:red", 1.4),
              "vision-gt": ("angle(vision, GT)", "tab:blue", 1.0),
              "imu-gt": ("angle(IMU, GT)", "tab:green", 1.0)}
    for key, (label, color, lw) in styles.items():
        ax.plot(t, angles[key], color=color, lw=lw, label=label)
    ax.axhline(math.degrees(threshold), color="black", ls="--", lw=1.0,
               label=rf"threshold $\theta_t$ = {threshold:g} rad ({math.degrees(threshold):.1f}°)")
    ax.set_xlim(t[0], t[-1] if len(t) > 1 else t[0] + 1)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle between bone vectors (°)")
    sec = ax.secondary_yaxis("right", functions=(np.radians, np.degrees))
    sec.set_ylabel("(rad)")
    name = bone.replace("_", " ") if isinstance(bone, str) else result.skeleton.names[joint]
    ax.set_title(f"Bone-vector angles, {name}, {_seq_title(seq)}; vision = AlgTri baseline")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=5, frameon=False)
    return fig


def _hardest_frames(result: ExperimentResult, count: int, gap: int = 10) -> list[tuple[int, int]]:
    """``count`` (sequence, frame) pairs of largest baseline MPJPE, ``gap`` frames apart."""
    cands = []
    for i, s in enumerate(result.sequences):
        if "baseline" in s.poses:
            e = torch.nanmean(per_joint_error(s.poses["baseline"].double(), s.gt.double()), dim=1)
            cands += [(float(v), i, f) for f, v in enumerate(e.tolist()) if math.isfinite(v)]
    picked: list[tuple[int, int]] = []
    for _, i, f in sorted(cands, reverse=True):
        if all(i != pi or abs(f - pf) >= gap for pi, pf in picked):
            picked.append((i, f))
            if len(picked) == count:
                break
    return picked


def _pick_views(cameras: list, count: int) -> list[int]:
    """Views whose optical axes are the most different (greedy, starting from view 0)."""
    axes = [c.R[2].double() for c in cameras]
    picked = [0]
    while len(picked) < min(count, len(cameras)):
        rest = [v for v in range(len(cameras)) if v not in picked]
        score = [min(float(torch.linalg.cross(axes[v], axes[p]).norm()) for p in picked) for v in rest]
        picked.append(rest[max(range(len(rest)), key=score.__getitem__)])
    return picked


def _up_axis(gt: torch.Tensor) -> int:
    """The world axis along which the body is tallest (median extent over frames)."""
    extent = gt.amax(dim=-2) - gt.amin(dim=-2)  # (T, 3)
    return int(torch.nanmedian(extent, dim=0).values.argmax())


def _views(seq: SequenceResult, n_views: int) -> list[tuple[str, object, int | None]]:
    """(label, projector, view index) triples: camera projections, or two orthographic ones."""
    if seq.cameras:
        names = [c.name if c.name and not c.name.isdigit() else f"camera {c.name or v}"
                 for v, c in enumerate(seq.cameras)]
        return [(f"{names[v]} (pixels)", seq.cameras[v].project, v)
                for v in _pick_views(seq.cameras, n_views)]
    up = _up_axis(seq.gt.double())
    a, b = [i for i in range(3) if i != up]
    axis = "xyz"
    return [(f"orthographic {axis[h]}-{axis[up]} (mm)",
             lambda p, h=h: torch.stack([p[..., h], -p[..., up]], -1), None) for h in (a, b)]


def _draw(ax, uv: torch.Tensor, parents: tuple[int, ...], color: str, lw: float,
          left: frozenset[int] = frozenset(), **kw) -> None:
    """Bones of ``uv`` ``(J, 2)``; those owned by ``left`` joints dashed (to see L/R swaps)."""
    for j, p in enumerate(parents):
        if p >= 0:
            ax.plot(uv[[p, j], 0], uv[[p, j], 1], color=color, lw=lw, solid_capstyle="round",
                    ls=(0, (2.5, 1.2)) if j in left else "-", **kw)
            kw.pop("label", None)


def plot_skeletons(result: ExperimentResult, n_frames: int = 2, n_views: int = 2) -> Figure:
    """Fig. 6: rows = the ``n_frames`` frames of largest baseline MPJPE x ``n_views`` camera views
    (the most different ones), columns = methods; each panel draws the method (colour, left-side
    bones dashed) over the
    ground truth (grey), its MPJPE on that frame in the title; the baseline panel adds the 2D
    detections of that view. Without cameras the views are two orthographic projections."""
    methods = [m for m in result.methods if any(m in s.poses for s in result.sequences)]
    frames = _hardest_frames(result, n_frames)
    rows = [(i, f, *view) for i, f in frames for view in _views(result.sequences[i], n_views)]
    fig = Figure(figsize=(2.9 * len(methods), 2.9 * max(1, len(rows))), layout="constrained")
    parents = result.skeleton.parents
    left = frozenset(a for a, _ in result.skeleton.left_right or ())
    for r, (i, f, label, proj, v) in enumerate(rows):
        seq = result.sequences[i]
        gt = seq.gt[f].double()
        uvs = {m: proj(seq.poses[m][f].double()) for m in methods if m in seq.poses}
        uv_gt = proj(gt)
        pts = torch.cat([uv_gt, *uvs.values()])
        pts = pts[torch.isfinite(pts).all(-1)]
        lo, hi = pts.amin(0), pts.amax(0)
        center, half = (lo + hi) / 2, float((hi - lo).max()) * 0.6 + 1e-6
        for c, m in enumerate(methods):
            ax = fig.add_subplot(len(rows), len(methods), r * len(methods) + c + 1)
            _draw(ax, uv_gt, parents, "0.6", 3.2, alpha=0.8, label="ground truth")
            if m in uvs:
                err = float(torch.nanmean(per_joint_error(seq.poses[m][f].double(), gt)))
                _draw(ax, uvs[m], parents, method_color(m, result.methods), 1.6, left,
                      label=method_label(m))
                ax.scatter(uvs[m][:, 0], uvs[m][:, 1], s=6, color=method_color(m, result.methods), zorder=3)
                ax.set_title(f"{method_label(m)}: {err:.1f} mm", fontsize=9)
            if m == "baseline" and seq.detections is not None and v is not None:
                d = seq.detections[f, v].double()
                ax.scatter(d[:, 0], d[:, 1], marker="x", s=14, lw=0.8, color="tab:purple",
                           label="2D detections", zorder=4)
            ax.set_xlim(float(center[0]) - half, float(center[0]) + half)
            ax.set_ylim(float(center[1]) + half, float(center[1]) - half)  # image rows grow down
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if c == 0:
                ax.set_ylabel(f"{_seq_name(seq)}\nframe {f}, {label}", fontsize=8)
    handles = {}
    for ax in fig.axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    fig.legend(handles.values(), handles.keys(), loc="outside lower center", ncol=len(handles),
               fontsize=9, frameon=False)
    fig.suptitle("Hardest frames of the baseline: each method (colour; left side dashed) over the "
                 "ground truth (grey)")
    return fig


#: Limb bones of the bone-length figure, by anatomical name or joint name (the bone ending there).
DEFAULT_BONES = ("right_upper_arm", "right_forearm", "left_thigh", "left_calf")


def plot_bone_lengths(
    result: ExperimentResult, bones: tuple[str | int, ...] | None = None, sequence: int | None = None
) -> Figure:
    """Fig. 7: lengths (mm) of a few bones along a sequence (default: where the baseline errs most),
    per method and for the ground truth; the legend gives each method's std over frames."""
    sk = result.skeleton
    try:
        spec = list(bones or DEFAULT_BONES)
        joints = resolve_imu_joints(sk, spec)
    except ValueError:
        if bones is not None:
            raise
        joints = tuple(result.imu_joints[:4])
        spec = list(joints)
    seq = result.sequences[_sequence(result, sequence)]
    t = (torch.arange(seq.gt.shape[0], dtype=torch.float64) / seq.fps).numpy()
    lengths = {m: sk.bone_lengths(p.double()) for m, p in seq.poses.items()}
    gt_len = sk.bone_lengths(seq.gt.double())
    ncols = 2 if len(joints) > 1 else 1
    nrows = math.ceil(len(joints) / ncols)
    fig = Figure(figsize=(6.0 * ncols, 3.0 * nrows), layout="constrained")
    for n, j in enumerate(joints):
        ax = fig.add_subplot(nrows, ncols, n + 1)
        constant = 0
        for m in result.methods:
            if m in lengths:
                x = lengths[m][:, j]
                std = float(torch.sqrt(torch.nanmean((x - torch.nanmean(x)) ** 2)))
                # Constant traces (FK fusions) coincide: draw them as nested bands, widest first,
                # so neither hides the other nor the GT's dashes.
                lw = 1.0 if std >= 0.05 else max(1.5, 5.0 - 1.8 * constant)
                constant += std < 0.05
                ax.plot(t, x.numpy(), color=method_color(m, result.methods), lw=lw,
                        label=f"{method_label(m)} (std {std:.1f} mm)", zorder=1 if lw > 1 else 2)
        ax.plot(t, gt_len[:, j].numpy(), color=GT_COLOR, ls="--", lw=1.2, label="ground truth",
                zorder=3)
        lo, hi = ax.get_ylim()
        if hi - lo < 20.0:  # constant traces: show them flat, not float noise magnified
            lo, hi = (lo + hi) / 2 - 10.0, (lo + hi) / 2 + 10.0
        ax.set_ylim(lo, hi + 0.55 * (hi - lo))  # room for the legend above the traces
        ax.ticklabel_format(axis="y", useOffset=False)
        name = sk.names
        anat = spec[n].replace("_", " ") + " " if isinstance(spec[n], str) and "_" in spec[n] else ""
        ax.set_title(f"{anat}({name[sk.parents[j]]} → {name[j]})"
                     f"{', IMU bone' if j in result.imu_joints else ''}", fontsize=10)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("bone length (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", ncol=3, framealpha=0.85)
    fig.suptitle(f"Bone lengths along {_seq_title(seq)}: the baseline stretches, fusions through "
                 "FK (KineFuse, AdaDeepFuse) keep the rest lengths")
    return fig
