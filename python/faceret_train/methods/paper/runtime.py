"""Where the paper configuration trains: the device, one process or one of a `torchrun` group
(gloo on CPU, NCCL on CUDA), threads, the allocator, and stopping on a signal after the
iteration in flight."""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

from ...core.errors import FaceretError


@dataclass
class Runtime:
    device: torch.device
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise FaceretError("--device cuda: no CUDA device is available")
        return torch.device("cuda", local_rank % torch.cuda.device_count())
    if name == "cpu":
        return torch.device("cpu")
    raise FaceretError(f"unknown device '{name}' (auto, cpu, cuda)")


def setup_runtime(device: str, threads: int | None) -> Runtime:
    """Single process, or one process of a `torchrun` group (WORLD_SIZE > 1)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    dev = resolve_device(device, local_rank)
    if dev.type == "cpu":
        # measured on the shared 2-core machine (load 3-6): one thread per process was
        # faster than two
        n = threads or 1
        torch.set_num_threads(n)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if dev.type == "cuda" else "gloo")
        if dev.type == "cuda":
            torch.cuda.set_device(dev)
    return Runtime(device=dev, rank=rank, world_size=world, local_rank=local_rank)


def tune_allocator() -> None:
    """glibc: keep freed large blocks in the heap instead of returning them with munmap, so
    the many equal-sized activations of a training step reuse memory without page faults."""
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 30)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, 1 << 30)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass


class StopRequest:
    """Ctrl-C (SIGINT) and SIGTERM while training: the first asks the loop to stop after the
    iteration in flight (it saves a whole state, so a resumed run continues the uninterrupted
    one from exactly there); a second one stops at once, keeping the last checkpoint."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None

    def asked(self) -> bool:
        return self.signum is not None

    def _handler(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum
        print(
            f"\n{signal.Signals(signum).name}: stopping after this iteration "
            "(again to stop at once, without saving it)",
            file=sys.stderr,
        )

    def install(self) -> dict[int, Any]:
        previous: dict[int, Any] = {}
        for s in self.SIGNALS:
            try:
                previous[s] = signal.signal(s, self._handler)
            except ValueError:  # not the main thread: signals stay as they are
                pass
        return previous

    @staticmethod
    def uninstall(previous: dict[int, Any]) -> None:
        for s, handler in previous.items():
            signal.signal(s, handler)
