"""What this machine can give a command, checked before the work starts: memory and torch devices."""

from __future__ import annotations

import os
from typing import Any

from .errors import InputError


def available_memory() -> int:
    """Bytes of memory available now (Linux MemAvailable; else the free physical pages)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


def check_memory(needed: float, what: str) -> None:
    """Refuse a job whose arrays cannot fit, saying how much it needs (better than dying halfway)."""
    have = available_memory()
    if needed > have:
        raise InputError(f"{what} need about {_gib(needed)} of memory, {_gib(have)} is available: ask for less")


def torch_device(name: str) -> Any:
    """The torch device `name` if a tensor can live there (cuda needs a CUDA build and a GPU)."""
    import torch

    try:
        device = torch.device(name)
        torch.empty(1, device=device)
    except (RuntimeError, AssertionError, ValueError) as e:
        reason = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise InputError(f"--device {name}: not usable on this machine ({reason})") from None
    return device
