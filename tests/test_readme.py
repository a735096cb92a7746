"""The README's Python examples run as written."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parent.parent / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)


def test_the_python_examples_run_in_order(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocks = _python_blocks()
    assert len(blocks) >= 3
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(README), "exec"), namespace)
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
