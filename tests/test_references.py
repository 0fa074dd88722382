"""Every reference in the docstrings and the docs resolves: a Sphinx role naming
``noisy_agents.<...>``, a dotted ``noisy_agents.<...>`` name in the docs, and a path of the
repository (``src/...``, ``tests/...``, ``benchmarks/...``, ``experiments/...``, ``docs/...``).
A function renamed or a file moved leaves no pointer to nothing behind."""

from __future__ import annotations

import dataclasses
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted((ROOT / "src" / "noisy_agents").rglob("*.py"))
DOCS = sorted([*ROOT.glob("*.md"), *(ROOT / "docs").rglob("*.md")])
ROLE = re.compile(r":(?:func|meth|class|mod|data|attr|exc|obj):`~?(noisy_agents(?:\.\w+)+)`")
DOTTED = re.compile(r"`(noisy_agents(?:\.\w+)+)`")
PATH = re.compile(
    r"`((?:src|tests|benchmarks|experiments|docs)/[\w./-]+\.(?:py|md|yaml|json|csv))`"
)


def resolves(dotted: str) -> bool:
    """Whether ``dotted`` names a module, or an attribute (a dataclass field too) of one."""
    parts = dotted.split(".")
    for split in range(len(parts), 0, -1):
        try:
            found = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for name in parts[split:]:
            fields = (
                {f.name for f in dataclasses.fields(found)}
                if dataclasses.is_dataclass(found)
                else set()
            )
            annotated = name in getattr(found, "__annotations__", {})
            if not (hasattr(found, name) or name in fields or annotated):
                return False
            found = getattr(found, name, None)
        return True
    return False


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_docstring_role_resolves(path):
    unresolved = sorted({m for m in ROLE.findall(path.read_text()) if not resolves(m)})
    assert not unresolved, f"{path.relative_to(ROOT)} names what does not exist: {unresolved}"


@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_name_and_path_in_the_docs_exists(path):
    text = path.read_text()
    names = sorted({m for m in DOTTED.findall(text) if not resolves(m)})
    paths = sorted({p for p in PATH.findall(text) if not (ROOT / p).exists()})
    assert not names and not paths, f"{path.relative_to(ROOT)}: no {names + paths}"
