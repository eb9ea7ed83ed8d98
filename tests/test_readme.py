"""The README's Python examples run as written (and their stated results hold)."""
import re
from pathlib import Path

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()


def test_readme_examples_run():
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert len(blocks) >= 2
    ns: dict = {}
    for code in blocks:
        exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - our own README
    assert tuple(ns["out"].verts.shape) == (2, 6890, 3)
    assert ns["mpjpe"](ns["fit"].joints, ns["s"].joints).mean().item() < 1e-3  # "~1e-5 mm"
