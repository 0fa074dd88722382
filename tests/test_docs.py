"""Docs that run: every ```python block of README.md and docs/*.md is executed here.

Each block runs as a reader would paste it: in a fresh namespace, in a temporary working
directory (so that it writes nothing into the repository). A block may register a Gymnasium env,
an env family or a reward method, as the docs show how to; the registries are restored after it.
A marker, an HTML comment (invisible on the site, visible in the source) on the last non-blank
line before the fence, makes the few exceptions explicit:

- ``<!-- no-run: why -->``: the block is compiled but not run (it trains for minutes, say);
- ``<!-- excerpt-of: path -->``: the block abridges a file that other tests run; its lines,
  ``...`` elisions and comments (from `` #`` on) aside, must appear in that file in that order.

Tracebacks name the page and its line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import pytest

from noisy_agents.envs import ENV_FAMILIES
from noisy_agents.rewards import REWARDS

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
MARKER = re.compile(r"<!--\s*(no-run|excerpt-of):\s*(.+?)\s*-->")


@dataclass(frozen=True)
class Snippet:
    """One ```python block: its page, the line of its opening fence, its code and marker."""

    page: Path
    line: int
    code: str
    marker: str | None = None  #: "no-run" or "excerpt-of"
    argument: str = ""  #: the marker's reason or file

    @property
    def name(self) -> str:
        return f"{self.page.relative_to(ROOT)}:L{self.line}"


def snippets(page: Path) -> list[Snippet]:
    """The ```python blocks of ``page``, each with the marker of the last non-blank line
    before its fence."""
    lines = page.read_text().splitlines()
    found = []
    for index, line in enumerate(lines):
        if line.strip() != "```python":
            continue
        end = next(i for i in range(index + 1, len(lines)) if lines[i].strip() == "```")
        before = next((text.strip() for text in reversed(lines[:index]) if text.strip()), "")
        marker = MARKER.fullmatch(before)
        found.append(
            Snippet(
                page,
                index + 1,
                "\n".join(lines[index + 1 : end]) + "\n",
                *(marker.groups() if marker else ()),
            )
        )
    return found


SNIPPETS = [snippet for page in PAGES for snippet in snippets(page)]


def code_lines(text: str) -> list[str]:
    """The lines of ``text`` that hold code: comments, blank lines and ``...`` elisions out."""
    stripped = (re.sub(r"\s+#.*$|^\s*#.*$", "", line).strip() for line in text.splitlines())
    return [line for line in stripped if line and line != "..."]


@pytest.fixture
def registries():
    """Gymnasium's env registry, the env families and the reward methods, as they were before the
    test."""
    envs, families, methods = dict(gym.registry), dict(ENV_FAMILIES), dict(REWARDS)
    yield
    gym.registry.clear()
    gym.registry.update(envs)
    ENV_FAMILIES.clear()
    ENV_FAMILIES.update(families)
    REWARDS.clear()
    REWARDS.update(methods)


@pytest.mark.parametrize("snippet", SNIPPETS, ids=[snippet.name for snippet in SNIPPETS])
def test_snippet_runs(snippet: Snippet, tmp_path, monkeypatch, registries):
    # Blank lines in front, so that a traceback's line numbers are the page's.
    code = compile("\n" * snippet.line + snippet.code, str(snippet.page), "exec")
    if snippet.marker == "no-run":
        pytest.skip(f"no-run: {snippet.argument}")  # it parsed, above
    if snippet.marker == "excerpt-of":
        source = code_lines((ROOT / snippet.argument).read_text())
        position = 0
        for line in code_lines(snippet.code):
            assert line in source[position:], f"{line!r} is not in {snippet.argument} (in order)"
            position = source.index(line, position) + 1
        return
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__main__"}
    try:
        exec(code, namespace)
    finally:
        # Vector envs may hold worker processes: end them with the test, not at exit.
        for value in namespace.values():
            if isinstance(value, gym.vector.VectorEnv | gym.Env):
                value.close()


def test_every_page_with_python_has_its_blocks_collected():
    """The collector sees blocks (a broken fence pattern would make every test above vanish)."""
    assert {snippet.page.name for snippet in SNIPPETS} >= {"README.md", "aep.md", "billiard.md"}
