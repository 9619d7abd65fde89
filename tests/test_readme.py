"""The README's Python section runs as printed: its first code block (solve on a user-written
model, vmap over e, a gradient with respect to a model parameter) in a fresh interpreter."""

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    text = README.read_text()
    section = text[text.index("## Python\n"):text.index("## Layout")]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_readme_python_section_runs_as_pasted(tmp_path):
    blocks = _python_blocks()
    assert len(blocks) == 2 and len(blocks[0].splitlines()) < 30
    outputs = []
    for k, code in enumerate(blocks):
        script = tmp_path / f"block{k}.py"
        script.write_text(code)
        done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                              timeout=600, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        outputs.append(done.stdout)
    assert outputs[0].startswith("converged")  # the user-model solve converged
    assert outputs[1].strip()
