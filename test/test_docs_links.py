"""Every link in README.md and docs/ resolves, and every ``docs/...`` path the code, config
and docs mention exists: a moved or renamed page fails here, not in a reader's browser."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
#: ``[text](target)`` and ``![alt](target)``; the target ends at whitespace or ``)``
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
#: a ``docs/...`` path with a file extension, as code, config and prose cite pages and data
DOCS_PATH = re.compile(r"(?<![\w./-])docs/[\w./-]*\w\.(?:md|png|json|yaml|log|csv)")
#: where such paths are cited
CITING = ["README.md", "docs", "ttimpact_ros", "config", "test", "Makefile", "setup.py",
          "launch", ".ci"]


def _anchors(page: Path) -> set[str]:
    """GitHub's header anchors of a page: lower case, punctuation dropped, spaces to '-'."""
    out = set()
    for line in page.read_text().splitlines():
        m = re.match(r"#+\s+(.*)", line)
        if m:
            text = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower())
            out.add(text.replace(" ", "-"))
    return out


def _links() -> list[tuple[Path, str]]:
    out = []
    for page in PAGES:
        text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)   # not code blocks
        out += [(page, t) for t in LINK.findall(text)]
    return out


@pytest.mark.parametrize("page,target", _links(),
                         ids=lambda x: x.name if isinstance(x, Path) else x)
def test_markdown_link_resolves(page: Path, target: str) -> None:
    if re.match(r"[a-z]+:", target):           # http(s):, mailto: -- not checked offline
        return
    path, _, anchor = target.partition("#")
    dest = (page.parent / path).resolve() if path else page
    assert dest.exists(), f"{page.relative_to(ROOT)}: link to missing {target}"
    if anchor and dest.suffix == ".md":
        assert anchor in _anchors(dest), f"{page.relative_to(ROOT)}: no header #{anchor} in {path}"


def _cited() -> list[tuple[str, str]]:
    out = []
    for name in CITING:
        base = ROOT / name
        files = [base] if base.is_file() else sorted(p for p in base.rglob("*") if p.is_file()
                                                     and p.suffix in {".py", ".md", ".yaml",
                                                                      ".cfg", ""})
        for f in files:
            try:
                text = f.read_text()
            except UnicodeDecodeError:
                continue
            out += [(str(f.relative_to(ROOT)), m) for m in sorted(set(DOCS_PATH.findall(text)))]
    return out


def test_every_cited_docs_path_exists() -> None:
    missing = [(f, p) for f, p in _cited() if not (ROOT / p).exists()]
    assert not missing, "cited but missing: " + "; ".join(f"{f}: {p}" for f, p in missing)


def test_the_link_check_catches_a_broken_link(tmp_path: Path) -> None:
    page = tmp_path / "p.md"
    page.write_text("see [x](nope.md) and [y](p.md#missing)\n# Here\n")
    links = LINK.findall(page.read_text())
    assert links == ["nope.md", "p.md#missing"]
    assert not (tmp_path / "nope.md").exists() and "missing" not in _anchors(page)
    assert "here" in _anchors(page)


def test_every_node_executable_has_its_section_in_nodes_md() -> None:
    """docs/nodes.md documents each executable image_proc-style: a section per console
    script (the ``ttimpact`` CLI aside), each naming its subscribed and published topics."""
    import tomllib

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    text = (ROOT / "docs" / "nodes.md").read_text()
    sections = dict(re.findall(r"(?ms)^## (\S+)\n(.*?)(?=^## |\Z)", text))
    assert set(sections) == set(scripts) - {"ttimpact"}
    for name, body in sections.items():
        if name != "ttimpact_composed":
            assert "**Published topics**" in body and "**Parameters**" in body, name
