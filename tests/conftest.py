"""Shared test settings, and the commands installed beside the Python running the tests."""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest

# The console scripts of the environment the tests run in: `venv/bin/python -m pytest` without an
# activated venv has them here, not on PATH.
BIN = Path(sys.executable).parent


def command(name: str) -> str | None:
    """The console script `name` (sdcp, sdcp-verify) beside the running Python, else on PATH, else None."""
    exe = BIN / name
    return str(exe) if exe.exists() else shutil.which(name)


def command_env() -> dict[str, str]:
    """os.environ with the running Python's scripts first on PATH (for shell lines that say `sdcp ...`)."""
    env = os.environ.copy()
    env["PATH"] = os.pathsep.join([str(BIN), env.get("PATH", "")])
    return env


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    """One torch thread: 2 threads on a shared 2-core machine were 10x slower (BENCHMARKS.md)."""
    try:
        import torch
    except ImportError:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
