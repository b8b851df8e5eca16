"""How the selector's networks and their training run, never what they compute: memory
layouts, cached work, fused and host-side kernels that change speed, not values (beyond float
rounding).

:func:`current` is read by the code at each call; :func:`using` switches it for a block, so
``vbes bench selector --compare`` can time today's kernels against :data:`REFERENCE` (every
speed-up off: the code as it ran before them) in one run and show both give the same results.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass, fields

from vbes.config import ConfigError


@dataclass(frozen=True)
class Kernels:
    """The speed-ups in use (all on by default)."""

    channels_last: bool = True
    """3D feature grids in ``channels_last_3d`` memory (cells outermost, channels innermost),
    the layout oneDNN's 3D convolutions run fastest in, most of all their backward."""
    camera_cache: bool = True
    """Keep what a lift computes from a camera alone (pixel rays, the pixel and depth of every
    cell centre) per camera (:class:`vbes.perception.geometry.CameraCache`; CPU tensors only),
    and the last unprojection of a tensor's depth images, for when the same images come again."""
    lean_voxelize: bool = True
    """Cell indices from per-axis float comparisons (not a long tensor checked by ``all``), and
    voxelising by adding every point, those left out into one spare cell, instead of copying
    the kept points out first (no boolean indexing, no data-dependent sizes)."""
    array_boxes: bool = True
    """Box decoding's greedy non-maximum suppression over one host array of overlaps (not one
    tensor element at a time), and the depth fit's point-in-box tests of all boxes at once."""
    fused_adam: bool = True
    """Adam's update as one fused kernel over all parameters (``torch.optim.Adam(fused=True)``)
    instead of a loop of elementwise ops per parameter: the same update to float rounding."""


#: Every speed-up off: the baseline ``vbes bench selector --compare`` measures against.
REFERENCE = Kernels(**{f.name: False for f in fields(Kernels)})

#: The environment variable that picks a process's kernels (see :func:`from_environment`).
ENV = "VBES_KERNELS"


def from_environment(value: str | None = None) -> Kernels:
    """The kernels :data:`ENV` names: unset or ``all`` for every speed-up, ``reference`` for
    none (to check a result against the code before them), or a comma-separated list of the
    speed-ups to keep on (the fields of :class:`Kernels`)."""
    value = os.environ.get(ENV, "all") if value is None else value
    names = [f.name for f in fields(Kernels)]
    if value.strip() in ("", "all"):
        return Kernels()
    if value.strip() == "reference":
        return REFERENCE
    asked = [n.strip() for n in value.split(",") if n.strip()]
    unknown = [n for n in asked if n not in names]
    if unknown:
        raise ConfigError(f"{ENV}: expected all, reference or speed-ups of {names}, got {unknown}")
    return Kernels(**{n: n in asked for n in names})


_current = from_environment()


def current() -> Kernels:
    """The kernels the networks use now."""
    return _current


@contextlib.contextmanager
def using(kernels: Kernels) -> Iterator[None]:
    """Run a block with ``kernels``, restoring the previous ones after it."""
    global _current
    before, _current = _current, kernels
    try:
        yield
    finally:
        _current = before
