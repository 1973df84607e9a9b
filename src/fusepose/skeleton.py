"""The parametric skeleton: joint tree, presets, rest T-pose and bone lengths.

Conventions (see docs/conventions.md): positions in millimetres, poses ``(..., J, 3)``. Every
non-root joint ``j`` owns the bone ``parents[j] -> j``. The rest T-pose is built in the *body
frame*: ``+z`` up, ``+y`` the direction the subject faces, ``+x`` the subject's right; arms
horizontal, legs down.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import torch

from fusepose._checks import check_last_dims

_RIGHT = (1.0, 0.0, 0.0)
_LEFT = (-1.0, 0.0, 0.0)
_UP = (0.0, 0.0, 1.0)
_DOWN = (0.0, 0.0, -1.0)

# name -> (parent name, unit rest direction, default length in mm for a ~1.75 m adult)
_TOTALCAPTURE16 = {
    "root": (None, (0.0, 0.0, 0.0), 0.0),
    "rhip": ("root", _RIGHT, 95.0),
    "rkne": ("rhip", _DOWN, 430.0),
    "rank": ("rkne", _DOWN, 420.0),
    "lhip": ("root", _LEFT, 95.0),
    "lkne": ("lhip", _DOWN, 430.0),
    "lank": ("lkne", _DOWN, 420.0),
    "belly": ("root", _UP, 230.0),
    "neck": ("belly", _UP, 260.0),
    "nose": ("neck", _UP, 160.0),
    "lsho": ("neck", _LEFT, 170.0),
    "lelb": ("lsho", _LEFT, 290.0),
    "lwri": ("lelb", _LEFT, 250.0),
    "rsho": ("neck", _RIGHT, 170.0),
    "relb": ("rsho", _RIGHT, 290.0),
    "rwri": ("relb", _RIGHT, 250.0),
}

# The 17-joint Human3.6M order of the learnable-triangulation project (pelvis at index 6).
_HUMAN36M17 = {
    "RAnk": ("RKnee", _DOWN, 440.0),
    "RKnee": ("RHip", _DOWN, 450.0),
    "RHip": ("Pelvis", _RIGHT, 130.0),
    "LHip": ("Pelvis", _LEFT, 130.0),
    "LKnee": ("LHip", _DOWN, 450.0),
    "LAnk": ("LKnee", _DOWN, 440.0),
    "Pelvis": (None, (0.0, 0.0, 0.0), 0.0),
    "Spine": ("Pelvis", _UP, 230.0),
    "Thorax": ("Spine", _UP, 250.0),
    "Head": ("Neck/Nose", _UP, 115.0),
    "RWri": ("RElb", _RIGHT, 250.0),
    "RElb": ("RSho", _RIGHT, 280.0),
    "RSho": ("Thorax", _RIGHT, 150.0),
    "LSho": ("Thorax", _LEFT, 150.0),
    "LElb": ("LSho", _LEFT, 280.0),
    "LWri": ("LElb", _LEFT, 250.0),
    "Neck/Nose": ("Thorax", _UP, 115.0),
}

_PRESETS = {"totalcapture16": _TOTALCAPTURE16, "human36m17": _HUMAN36M17}

_SIDE_PREFIXES = (("left", "right"), ("l", "r"))


def _mirror_name(name: str) -> str | None:
    """The name of the mirror joint by a left/right prefix (``lelb`` <-> ``relb``), or None."""
    low = name.lower()
    for left, right in _SIDE_PREFIXES:
        for a, b in ((left, right), (right, left)):
            if low.startswith(a) and len(name) > len(a):
                head = name[: len(a)]
                swapped = (
                    b.upper() if head.isupper() else (b.capitalize() if head[0].isupper() else b)
                )
                return swapped + name[len(a) :]
    return None


class LevelIndex:
    """Index tensors of a skeleton for batched sweeps down the tree, on one device.

    Joints are visited in level order (``order``), so each depth level is one contiguous slice
    ``[start, stop)`` and its parents are gathered from the previous level by a small local index.
    """

    def __init__(self, skeleton: Skeleton, device: torch.device | str | None) -> None:
        order = list(skeleton.topological_order)
        where = {j: i for i, j in enumerate(order)}
        self.parents = skeleton.parents_tensor(device)
        self.root = skeleton.root
        self.root_index = torch.tensor([skeleton.root], dtype=torch.long, device=device)
        self.order = torch.tensor(order, dtype=torch.long, device=device)
        self.inverse_order = torch.tensor(
            [where[j] for j in range(len(order))], dtype=torch.long, device=device
        )
        self.slices: list[tuple[int, int, torch.Tensor]] = []  # (start, stop, parent in prev level)
        start, prev_start = 1, 0
        for level in skeleton.levels[1:]:
            local = [where[skeleton.parents[j]] - prev_start for j in level]
            self.slices.append(
                (start, start + len(level), torch.tensor(local, dtype=torch.long, device=device))
            )
            prev_start, start = start, start + len(level)
        # Pointer jumping (few ops for small batches): ``jumps[s][j]`` is the 2^s-th ancestor of
        # ``j``, or ``J`` (a sentinel entry appended to the joints) past the root; after
        # ``len(jumps)`` steps a prefix product/sum covers the whole path root -> j.
        J = len(order)
        up = [p if p >= 0 else J for p in skeleton.parents] + [J]
        self.jumps: list[torch.Tensor] = []
        for _ in range((len(skeleton.levels) - 1).bit_length()):
            self.jumps.append(torch.tensor(up, dtype=torch.long, device=device))
            up = [up[a] for a in up]

    def accumulate(self, offsets: torch.Tensor) -> torch.Tensor:
        """Sums down the tree: ``out_j = sum of offsets on the path root -> j`` (root's included).

        ``(..., J, C) -> (..., J, C)``; a NaN offset reaches only its joint's descendants.
        """
        x = offsets.index_select(-2, self.order)
        levels = [x[..., :1, :]]
        for start, stop, parent in self.slices:
            levels.append(levels[-1].index_select(-2, parent) + x[..., start:stop, :])
        return torch.cat(levels, dim=-2).index_select(-2, self.inverse_order)


_PRESET_CACHE: dict[tuple[type, str], Skeleton] = {}


@dataclass(frozen=True)
class Skeleton:
    """An immutable kinematic tree.

    Args:
        names: joint names, ``J`` of them, unique.
        parents: parent index of each joint, ``-1`` for the (single) root.
        rest_directions: optional ``J`` unit directions of each joint's bone in the rest T-pose
            (body frame, see the module docstring); needed by :meth:`rest_pose`.
        default_lengths: optional ``J`` bone lengths in mm (root 0) of a typical subject.
        left_right: optional pairs ``(left_index, right_index)``; found from name prefixes
            (``l``/``r``, ``left``/``right``, any case) when not given.
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    rest_directions: tuple[tuple[float, float, float], ...] | None = None
    default_lengths: tuple[float, ...] | None = None
    left_right: tuple[tuple[int, int], ...] | None = field(default=None)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_level_cache", {})  # device -> LevelIndex (not a field)
        names, parents = tuple(self.names), tuple(int(p) for p in self.parents)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", parents)
        if len(names) != len(parents):
            raise ValueError(f"names has {len(names)} entries but parents has {len(parents)}")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"joint names must be unique, repeated: {dup}")
        roots = [j for j, p in enumerate(parents) if p == -1]
        if len(roots) != 1:
            raise ValueError(f"parents must have exactly one root (-1), found {len(roots)}")
        for j, p in enumerate(parents):
            if p != -1 and not 0 <= p < len(names):
                raise ValueError(f"parents[{j}] = {p} is not a joint index or -1")
        # Every joint must reach the root without a cycle.
        for j in range(len(names)):
            seen, k = set(), j
            while k != -1:
                if k in seen:
                    raise ValueError(f"parents has a cycle through joint {names[j]!r}")
                seen.add(k)
                k = parents[k]
        if self.rest_directions is not None:
            dirs = tuple(tuple(float(c) for c in d) for d in self.rest_directions)
            if len(dirs) != len(names) or any(len(d) != 3 for d in dirs):
                raise ValueError(f"rest_directions must be {len(names)} 3-vectors")
            object.__setattr__(self, "rest_directions", dirs)
        if self.default_lengths is not None:
            lengths = tuple(float(x) for x in self.default_lengths)
            if len(lengths) != len(names):
                raise ValueError(f"default_lengths must have {len(names)} entries")
            object.__setattr__(self, "default_lengths", lengths)
        if self.left_right is None:
            index = {n: i for i, n in enumerate(names)}
            pairs = []
            for i, n in enumerate(names):
                m = _mirror_name(n)
                if m is not None and m in index and n.lower().startswith("l"):
                    pairs.append((i, index[m]))
            object.__setattr__(self, "left_right", tuple(pairs))
        else:
            object.__setattr__(
                self, "left_right", tuple((int(a), int(b)) for a, b in self.left_right)
            )

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def preset(cls, name: str) -> Skeleton:
        """A built-in skeleton: ``"totalcapture16"`` or ``"human36m17"``."""
        if name not in _PRESETS:
            raise ValueError(f"unknown skeleton preset {name!r}; choose one of {sorted(_PRESETS)}")
        key = (cls, name)  # immutable, so one instance per preset (and its cached indices)
        if key not in _PRESET_CACHE:
            _PRESET_CACHE[key] = cls._build_preset(name)
        return _PRESET_CACHE[key]

    @classmethod
    def _build_preset(cls, name: str) -> Skeleton:
        table = _PRESETS[name]
        names = tuple(table)
        index = {n: i for i, n in enumerate(names)}
        parents = tuple(-1 if p is None else index[p] for p, _, _ in table.values())
        return cls(
            names=names,
            parents=parents,
            rest_directions=tuple(d for _, d, _ in table.values()),
            default_lengths=tuple(length for _, _, length in table.values()),
        )

    @classmethod
    def from_parent_names(
        cls, names: Sequence[str], parent_names: Sequence[str | None], **kwargs
    ) -> Skeleton:
        """A custom skeleton from joint names and each joint's parent name (None for the root)."""
        index = {n: i for i, n in enumerate(names)}
        parents = []
        for n, p in zip(names, parent_names, strict=True):
            if p is not None and p not in index:
                raise ValueError(f"parent {p!r} of joint {n!r} is not a joint name")
            parents.append(-1 if p is None else index[p])
        return cls(names=tuple(names), parents=tuple(parents), **kwargs)

    # -- structure ----------------------------------------------------------------------------

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def __len__(self) -> int:
        return len(self.names)

    @property
    def root(self) -> int:
        """Index of the root joint."""
        return self.parents.index(-1)

    @cached_property
    def depths(self) -> tuple[int, ...]:
        """Depth of each joint (root 0)."""
        out = []
        for j in range(self.num_joints):
            d, k = 0, self.parents[j]
            while k != -1:
                d, k = d + 1, self.parents[k]
            out.append(d)
        return tuple(out)

    @cached_property
    def levels(self) -> tuple[tuple[int, ...], ...]:
        """Joint indices grouped by depth: ``levels[0] == (root,)``."""
        depth = self.depths
        return tuple(
            tuple(j for j in range(self.num_joints) if depth[j] == d) for d in range(max(depth) + 1)
        )

    @cached_property
    def topological_order(self) -> tuple[int, ...]:
        """Joint indices with every parent before its children (level by level)."""
        return tuple(j for level in self.levels for j in level)

    @cached_property
    def children(self) -> tuple[tuple[int, ...], ...]:
        """Direct children of each joint."""
        return tuple(
            tuple(c for c, p in enumerate(self.parents) if p == j) for j in range(self.num_joints)
        )

    def ancestors(self, joint: int | str) -> tuple[int, ...]:
        """Ancestors of ``joint``, nearest first, root last (empty for the root)."""
        out, k = [], self.parents[self.index(joint)]
        while k != -1:
            out.append(k)
            k = self.parents[k]
        return tuple(out)

    def descendants(self, joint: int | str) -> tuple[int, ...]:
        """All joints below ``joint`` (not including it), in topological order."""
        j = self.index(joint)
        return tuple(k for k in self.topological_order if j in self.ancestors(k))

    def index(self, joint: int | str) -> int:
        """Index of a joint given by name (exact, else case-insensitive) or index."""
        if isinstance(joint, int):
            if not -self.num_joints <= joint < self.num_joints:
                raise ValueError(f"joint index {joint} out of range for {self.num_joints} joints")
            return joint % self.num_joints
        try:
            return self.names.index(joint)
        except ValueError:
            lowered = [n.lower() for n in self.names]
            if str(joint).lower() in lowered:
                return lowered.index(str(joint).lower())
            raise ValueError(
                f"unknown joint name {joint!r}; this skeleton has {list(self.names)}"
            ) from None

    def indices(self, joints: Iterable[int | str]) -> tuple[int, ...]:
        """Indices of several joints given by name or index."""
        return tuple(self.index(j) for j in joints)

    @cached_property
    def bone_pairs(self) -> tuple[tuple[int, int], ...]:
        """Mirror bones: ``(left_joint, right_joint)`` pairs, each joint owning its bone."""
        return tuple(self.left_right or ())

    # -- geometry -----------------------------------------------------------------------------

    def parents_tensor(self, device: torch.device | str | None = None) -> torch.Tensor:
        """Parents as a long tensor, the root pointing at itself (handy for gathers)."""
        p = [j if q == -1 else q for j, q in enumerate(self.parents)]
        return torch.tensor(p, dtype=torch.long, device=device)

    def bone_vectors(self, pose: torch.Tensor) -> torch.Tensor:
        """Bone vectors ``p_j - p_pa(j)`` of ``pose (..., J, 3)`` -> ``(..., J, 3)`` (root 0)."""
        check_last_dims(pose, "pose", (self.num_joints, 3))
        return pose - pose[..., self.parents_tensor(pose.device), :]

    def bone_lengths(self, pose: torch.Tensor) -> torch.Tensor:
        """Bone lengths of ``pose`` ``(..., J, 3)`` -> ``(..., J)``, the root's entry 0."""
        return torch.linalg.vector_norm(self.bone_vectors(pose), dim=-1)

    def default_bone_lengths(
        self, dtype: torch.dtype = torch.float32, device: torch.device | str | None = None
    ) -> torch.Tensor:
        """Typical adult bone lengths in mm ``(J,)``, for presets and skeletons that define them."""
        if self.default_lengths is None:
            raise ValueError("this skeleton has no default_lengths; pass bone lengths explicitly")
        return torch.tensor(self.default_lengths, dtype=dtype, device=device)

    def rest_pose(
        self, bone_lengths: torch.Tensor | None = None, world_from_body: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The rest T-pose from bone lengths, root at the origin.

        Args:
            bone_lengths: ``(..., J)`` mm (the root's entry is ignored); the preset's typical
                adult when None.
            world_from_body: optional unit quaternion ``(..., 4)`` (xyzw) turning the body frame
                (z up, facing +y) into the world frame of a dataset (e.g. a y-up one).

        Returns:
            ``(..., J, 3)`` joint positions in mm.
        """
        if self.rest_directions is None:
            raise ValueError("this skeleton has no rest_directions; give them to build a rest pose")
        if bone_lengths is None:
            bone_lengths = self.default_bone_lengths()
        check_last_dims(bone_lengths, "bone_lengths", (self.num_joints,))
        dirs = torch.tensor(
            self.rest_directions, dtype=bone_lengths.dtype, device=bone_lengths.device
        )
        dirs = dirs / torch.linalg.vector_norm(dirs, dim=-1, keepdim=True).clamp_min(1e-12)
        offsets = bone_lengths[..., :, None] * dirs
        if world_from_body is not None:
            import roma

            check_last_dims(world_from_body, "world_from_body", (4,))
            q = world_from_body.to(offsets)[..., None, :].expand(*offsets.shape[:-1], 4)
            offsets = roma.quat_action(q, offsets, is_normalized=False)
        return self.chain_sum(offsets)

    def level_index(self, device: torch.device | str | None = None) -> LevelIndex:
        """The :class:`LevelIndex` of this skeleton on ``device``, built on first use."""
        index = self._level_cache.get(device)
        if index is None:
            index = self._level_cache[device] = LevelIndex(self, device)
        return index

    def chain_sum(self, offsets: torch.Tensor) -> torch.Tensor:
        """Joint positions from per-bone offsets ``(..., J, 3)``: ``p_j`` is the sum of the offsets
        on the path root -> j, the root's offset being its position."""
        check_last_dims(offsets, "offsets", (self.num_joints, None))
        return self.level_index(offsets.device).accumulate(offsets)

    def estimate_bone_lengths(
        self,
        poses: torch.Tensor,
        symmetric: bool = False,
        valid: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Robust bone lengths of one subject from a whole, noisy sequence.

        The median over frames of each bone's length, ignoring frames where either end joint is
        NaN or marked invalid; with ``symmetric=True`` the samples of mirror bones (left/right)
        are pooled, giving both the same length.

        Args:
            poses: ``(..., J, 3)`` mm; every leading dim is pooled (frames, sequences).
            symmetric: pool left/right bones.
            valid: optional ``(..., J)`` bool mask of trustworthy joints.

        Returns:
            ``(J,)`` lengths in mm, root 0; NaN for a bone never observed.
        """
        check_last_dims(poses, "poses", (self.num_joints, 3))
        lengths = self.bone_lengths(poses).reshape(-1, self.num_joints)
        if valid is not None:
            if valid.shape != poses.shape[:-1]:
                raise ValueError(
                    f"valid must have shape {tuple(poses.shape[:-1])}, got {tuple(valid.shape)}"
                )
            v = valid.reshape(-1, self.num_joints)
            ok = v & v[:, self.parents_tensor(v.device)]
            lengths = torch.where(ok, lengths, torch.nan)
        if symmetric and self.bone_pairs:
            left = torch.tensor([a for a, _ in self.bone_pairs], device=lengths.device)
            right = torch.tensor([b for _, b in self.bone_pairs], device=lengths.device)
            pooled = torch.cat([lengths[:, left], lengths[:, right]], dim=0)
            med = torch.nanmedian(pooled, dim=0).values
            out = torch.nanmedian(lengths, dim=0).values
            out[left] = med
            out[right] = med
        else:
            out = torch.nanmedian(lengths, dim=0).values
        out[self.root] = 0.0
        return out
