"""Every ```python block of README.md and of the Markdown pages under docs/ runs as written, from
the repository root; and every relative link of those pages points to a file that exists."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
# [text](target) and ![alt](target), outside code: the target up to a space or the closing bracket
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
CODE = re.compile(r"^```.*?^```|`[^`\n]*`", re.S | re.M)


def page_name(page: Path) -> str:
    return page.relative_to(ROOT).as_posix()


def python_blocks(page: Path) -> list[tuple[int, str]]:
    """``(line of the block's first code line, code)`` for every python block of ``page``."""
    text = page.read_text()
    return [(text.count("\n", 0, m.start()) + 2, m.group(1)) for m in FENCE.finditer(text)]


BLOCKS = [(page_name(page), line, code) for page in PAGES for line, code in python_blocks(page)]


def test_pages_have_python_blocks():
    names = {name for name, _, _ in BLOCKS}
    assert BLOCKS
    assert any(name.startswith("docs/") for name in names), "no python block under docs/ is collected"


@pytest.mark.parametrize(("page", "line", "code"), BLOCKS, ids=[f"{page}:{line}" for page, line, _ in BLOCKS])
def test_block_runs(page, line, code, monkeypatch):
    monkeypatch.chdir(ROOT)
    exec(compile("\n" * (line - 1) + code, str(ROOT / page), "exec"), {"__name__": "__readme__"})


@pytest.mark.parametrize("page", PAGES, ids=[page_name(page) for page in PAGES])
def test_relative_links_exist(page):
    text = CODE.sub("", page.read_text())
    missing = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL (http:, mailto:) or an anchor in the same page
        path = target.split("#", 1)[0]
        if not (page.parent / path).exists():
            missing.append(target)
    assert not missing, f"{page_name(page)} links to missing files: {missing}"
