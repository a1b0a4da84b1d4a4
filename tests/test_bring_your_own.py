"""docs/bring-your-own.md is a test: every ```python and ```bash block runs, in order, in an empty
folder holding the example's SYSTEM.json (a closed loop that is not Mountain Car)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "bring-your-own.md"


def test_the_worked_example_runs(tmp_path: Path, monkeypatch) -> None:
    shutil.copy(ROOT / "examples" / "byo" / "double_integrator.system.json", tmp_path)
    monkeypatch.chdir(tmp_path)
    blocks = re.findall(r"```(python|bash)\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) >= 4
    for lang, code in blocks:
        if lang == "python":
            exec(compile(code, str(DOC), "exec"), {"__name__": "__doc_example__"})
        else:
            for line in code.strip().splitlines():
                r = subprocess.run(line, shell=True, capture_output=True, text=True, env=os.environ.copy())
                assert r.returncode == 0, f"{line}\n{r.stdout}\n{r.stderr}"
    assert {"TRAJ.npz", "regions.json", "boxes.json", "reach_regions.json", "reach_boxes.json"} <= {p.name for p in tmp_path.iterdir()}
