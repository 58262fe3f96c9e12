"""The docs site's API reference covers what the README shows: every module its Python
example imports from has a page entry (``::: module`` in docs/api/*.md)."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_module_the_readme_example_imports_is_in_the_api_reference():
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    imported = {m for b in blocks for m in re.findall(r"^from (\S+) import", b, flags=re.M)}
    assert "sim3d.render" in imported  # Renderer, the example's subject
    documented = {
        m for page in (ROOT / "docs" / "api").glob("*.md")
        for m in re.findall(r"^::: (\S+)", page.read_text(), flags=re.M)
    }  # fmt: skip
    assert imported <= documented, sorted(imported - documented)
