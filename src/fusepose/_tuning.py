"""Every crossover constant of the fast paths, in one place, with the benchmark that set it.

Each constant picks between two formulations of the same maths (tested to agree). They were
measured on a 2-core CPU with one thread per process; rerun the named benchmark after changing
one, and compare its ratio columns (figures from runs on a shared CPU are noisy).
"""

from __future__ import annotations

#: Frames from which FK, IK and KineFuse run the batch-last kernels of
#: :mod:`fusepose.kinematics._batch_last` instead of the batch-first ones (eager calls).
#: Set by ``benchmarks/kinematics.py``: the rows ``eager batch-first`` and ``eager batch-last``
#: cross between 64 and 4096 frames (``--sizes 16 32 64 80 128 256``).
LARGE_MIN = 80

#: Frames per block of the batch-last kernels on the CPU: a block's ``(J, C, c)`` intermediates
#: stay in a core's L2 cache. Set by ``benchmarks/kinematics.py`` at 65536 frames (``eager
#: batch-last`` and ``compiled``), with this value halved and doubled.
BLOCK = 4096

#: Elements from which :func:`fusepose.rotations.quat_mul` / ``quat_conj_mul`` use the component
#: form (fused multiply-adds) instead of one outer product and one ``(16, 4)`` matrix product.
#: Set by ``benchmarks/rotations.py`` (rows ``quat_mul``).
BILINEAR_MAX = 4096

#: Elements from which :func:`fusepose.rotations.cross` uses the component form instead of
#: ``torch.linalg.cross``. Set by ``benchmarks/rotations.py`` (rows ``cross``).
CROSS_COMPONENTS_MIN = 12288

#: Points per block of :func:`fusepose.triangulation.triangulate`: a block's float64
#: intermediates stay in cache. Set by ``benchmarks/triangulation.py``.
CHUNK_POINTS = 32768
