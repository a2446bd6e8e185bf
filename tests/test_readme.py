"""The README's Python example runs and does what it says."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_example_runs(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README.md has no python example"
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), scope)
    assert (tmp_path / "model.tme").exists()
    np.testing.assert_array_equal(scope["same"], scope["model"].predict(scope["X"]))
    assert scope["model"].score(scope["X"], scope["y"]) > 0.9
    np.testing.assert_allclose(
        scope["out"], scope["model"].predict(scope["X"][:1]), rtol=1e-12
    )
