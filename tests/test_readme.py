"""The README's Python examples run as written."""

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
# The Drake user's guide goes on from the README's Python examples.
GUIDE = REPO / "docs" / "drake_guide.md"


def _python_blocks(path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), re.S)


def test_the_python_examples_run_in_order(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _python_blocks(README) and len(_python_blocks(GUIDE)) >= 3
    namespace: dict = {}
    for path in (README, GUIDE):
        for block in _python_blocks(path):
            exec(compile(block, str(path), "exec"), namespace)
    assert (tmp_path / "run.npz").exists()
    # What the wind example says of its run.
    offset = namespace["offset"]
    assert 0.0 < np.abs(offset).max() < 1e-5
    windy, result = namespace["windy"], namespace["result"]
    k = int(np.argmin(np.abs(result.t - 0.1)))
    assert abs((windy[k] - result.q[k])[:, 0].mean() - 0.41e-3) < 0.01e-3
    np.testing.assert_array_equal(namespace["states"][:, :, 0:2], result.q)
    # The random Contexts: four different samples of the study.
    errors = namespace["errors"]
    assert len(set(errors)) == 4 and all(0.0 < e < 1.0 for e in errors)
    draws = namespace["draws"]
    assert namespace["seed"] is not None
    assert np.all((0.8 <= draws[:, 0]) & (draws[:, 0] <= 1.2))


@pytest.mark.slow
def test_the_monte_carlo_example_runs_as_written(tmp_path):
    """The first command of "Monte Carlo studies": 200 paired samples of
    paper_study (about 40 s on 2 cores)."""
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## Monte Carlo studies") :]
    block = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    first = block.replace("\\\n", " ").splitlines()[0]
    argv = shlex.split(first)
    assert argv[0] == "drake-formation" and argv[1] == "montecarlo"
    done = subprocess.run(
        [sys.executable, "-m", "drake_formation.cli", *argv[1:]],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads((tmp_path / "study" / "summary.json").read_text())
    assert summary["run"]["rows"] == 400
    assert set(summary["variants"]) == {
        "baseline",
        "controller.beta=0 controller.K_eps=0",
    }
    assert all(v["failed"] == 0 for v in summary["variants"].values())
