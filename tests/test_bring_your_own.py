"""docs/bring-your-own.md is a test: every ```python and ```bash block runs, in order, in an empty
folder (a closed loop that is not Mountain Car); its first block writes the shipped SYSTEM.json."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from conftest import command_env

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "bring-your-own.md"


def test_the_worked_example_runs(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # the doc's first block writes the example's files (`sdcp example byo .`)
    blocks = re.findall(r"```(python|bash)\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) >= 4
    for lang, code in blocks:
        if lang == "python":
            exec(compile(code, str(DOC), "exec"), {"__name__": "__doc_example__"})
        else:
            for line in code.strip().splitlines():
                r = subprocess.run(line, shell=True, capture_output=True, text=True, env=command_env())
                assert r.returncode == 0, f"{line}\n{r.stdout}\n{r.stderr}"
    assert {"double_integrator.system.json", "TRAJ.npz", "regions.json", "boxes.json", "reach_regions.json",
            "reach_boxes.json"} <= {p.name for p in tmp_path.iterdir()}
    assert (tmp_path / "double_integrator.system.json").read_bytes() == (ROOT / "examples" / "byo" / "double_integrator.system.json").read_bytes()


def test_example_is_never_written_over(tmp_path: Path) -> None:
    from sdcp.cli import main

    target = tmp_path / "double_integrator.system.json"
    target.write_text("mine")
    assert main(["example", "byo", str(tmp_path)]) == 2
    assert target.read_text() == "mine"
    assert main(["example", "byo", str(tmp_path / "new" / "dir")]) == 0 and (tmp_path / "new" / "dir" / target.name).is_file()
