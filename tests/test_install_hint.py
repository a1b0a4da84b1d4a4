"""`import sdcp._core` where Python took a source folder without the compiled module (a checkout's
root after a non-editable install) says so in the error, not a bare ModuleNotFoundError."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import sdcp


def test_missing_core_says_the_source_folder_shadows_the_install(tmp_path: Path) -> None:
    (tmp_path / "sdcp").mkdir()
    shutil.copy(Path(sdcp.__file__), tmp_path / "sdcp" / "__init__.py")  # the source folder, no compiled module
    # -S: no site-packages (and no editable-install finder), so only the folder in the cwd is seen
    r = subprocess.run([sys.executable, "-S", "-c", "import sdcp._core"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 1
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("ModuleNotFoundError: sdcp._core, the compiled engine, is not in ")
    assert "shadows the installed package" in last and "pip install -e ." in last


def test_the_installed_core_still_imports() -> None:
    r = subprocess.run([sys.executable, "-c", "import sdcp._core, sdcp.interval; print(sdcp._core.__name__)"],
                       capture_output=True, text=True, cwd=Path(sdcp.__file__).parent.parent)
    assert r.returncode == 0 and r.stdout.strip() == "sdcp._core", r.stderr
