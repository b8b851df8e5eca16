"""Data-parallel training across processes (``torch.distributed``), as the losses need it.

Each process of a data-parallel run computes the losses of its own share of the batch, and
DistributedDataParallel averages the gradients over the processes. A loss that is a mean over
a data-dependent count (the tried behaviors, the occupied cells) needs that count summed over
every process, or the average of the processes' gradients is not the gradient of the whole
batch's loss: :func:`global_sum` gives that count and :func:`mean_share` the process's share of
the mean. Without a process group (or of one process) both cost nothing: no collective runs,
and the figures are those of a plain single-process mean, bit for bit.

:func:`start` joins the process group that ``torchrun`` (or ``vbes train selector --ddp N``)
describes in the environment: gloo for CPUs, NCCL for GPUs, one GPU per process.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import timedelta
from typing import TypeVar

import torch
import torch.distributed as dist
from torch import Tensor

#: How long a process waits in a collective (e.g. while rank 0 alone validates and checkpoints).
TIMEOUT = timedelta(hours=2)

_alone = False

T = TypeVar("T")


def active() -> bool:
    """Whether this process trains in a group of more than one (and is not inside :func:`alone`)."""
    return not _alone and dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def world_size() -> int:
    """Processes of the group (1 without one, or inside :func:`alone`)."""
    return dist.get_world_size() if active() else 1


def rank() -> int:
    """This process's rank in the group (0 without one)."""
    return dist.get_rank() if dist.is_available() and dist.is_initialized() else 0


@contextmanager
def alone() -> Iterator[None]:
    """Compute as one process (no collectives): what rank 0 does while the others wait, e.g. validate."""
    global _alone
    before, _alone = _alone, True
    try:
        yield
    finally:
        _alone = before


def global_sum(t: Tensor) -> Tensor:
    """``t`` summed over every process (detached), for a loss's denominator; ``t`` itself
    without a group."""
    if not active():
        return t
    total = t.detach().clone()
    dist.all_reduce(total)
    return total


def global_mean(t: Tensor) -> Tensor:
    """``t`` (detached) averaged over every process, e.g. a logged loss; ``t`` itself without a group."""
    if not active():
        return t
    return global_sum(t) / dist.get_world_size()


def mean_share(local_sum: Tensor, count: Tensor) -> Tensor:
    """This process's share of a mean over every process's elements: ``local_sum`` over the
    ``count`` of all of them (:func:`global_sum`; at least 1), times the processes, so that the
    mean of the processes' gradients (DistributedDataParallel's) is the gradient of the mean
    over the whole batch. Without a group: ``local_sum / count``."""
    share = local_sum / count.clamp(min=1.0)
    return share * dist.get_world_size() if active() else share


def agree(flag: bool) -> bool:
    """Rank 0's ``flag`` on every process (e.g. whether to stop at the time limit), so all stop together."""
    if not active():
        return flag
    value = torch.tensor([int(flag)], device=_collective_device())
    dist.broadcast(value, src=0)
    return bool(value.item())


def broadcast_object(value: T) -> T:
    """Rank 0's ``value`` (any picklable object, e.g. a checkpoint it read) on every process."""
    if not active():
        return value
    box = [value]
    dist.broadcast_object_list(box, src=0, device=_collective_device())
    return box[0]


def barrier() -> None:
    """Wait for every process (a no-op without a group)."""
    if active():
        dist.barrier()


def _collective_device() -> torch.device:
    """Where the group's tensors live: the process's GPU for NCCL, else the CPU."""
    if dist.get_backend() == "nccl":
        return torch.device("cuda", torch.cuda.current_device())
    return torch.device("cpu")


def env_world_size() -> int:
    """The processes the environment describes (``WORLD_SIZE``, set by torchrun; 1 where unset)."""
    return int(os.environ.get("WORLD_SIZE", "1"))


def local_processes() -> int:
    """Processes of the group on this machine (``LOCAL_WORLD_SIZE``; 1 where unset)."""
    return int(os.environ.get("LOCAL_WORLD_SIZE", "1"))


def local_rank() -> int:
    """This process's index on its machine (``LOCAL_RANK``; 0 where unset): its GPU."""
    return int(os.environ.get("LOCAL_RANK", "0"))


def start(device_type: str) -> bool:
    """Join the process group the environment describes, where it describes one of more than
    one process (False otherwise, and where a group is already up): gloo for ``cpu``, NCCL for
    ``cuda`` with this process on ``cuda:LOCAL_RANK``; collectives wait :data:`TIMEOUT`."""
    if env_world_size() <= 1 or dist.is_initialized():
        return False
    if device_type == "cuda":
        device = torch.device("cuda", local_rank())
        torch.cuda.set_device(device)
        dist.init_process_group("nccl", timeout=TIMEOUT, device_id=device)
    else:
        dist.init_process_group("gloo", timeout=TIMEOUT)
    return True


def stop() -> None:
    """Leave the process group (where one is up)."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def device(asked: torch.device) -> torch.device:
    """Where this process computes: ``asked``, but in a group on GPUs this process's own GPU
    (``cuda:LOCAL_RANK``)."""
    if active() and asked.type == "cuda":
        return torch.device("cuda", local_rank())
    return asked
