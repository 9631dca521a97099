"""The documentation holds together: every relative link in README.md, CONTRIBUTING.md, docs/*.md and
cluster/README.md names a file that exists (and, with ``#anchor``, a heading of that file with that
GitHub slug), every ``sami-ray <subcommand>`` they show in code is one the CLI has, and the README stays
short. No Ray is started: the CLI's parser is built and read."""

import argparse
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted(
    {
        ROOT / "README.md",
        ROOT / "CONTRIBUTING.md",
        ROOT / "cluster" / "README.md",
        ROOT / "examples" / "custom_family" / "README.md",
        *(ROOT / "docs").glob("*.md"),
    }
)
README_MAX_LINES = 300

FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")
CODE_SPAN = re.compile(r"(`+)(.+?)(?<!`)\1(?!`)", re.DOTALL)
LINK = re.compile(r"!?\[(?P<text>[^\]]*)\]\((?P<target><[^>]*>|[^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
SUBCOMMAND = re.compile(r"(?<![\w/.~-])sami-ray\s+([a-z][a-z0-9_-]*)")  # not inside a path or a longer name


def split_code(text: str) -> tuple[str, list[str]]:
    """(the text outside fenced code blocks, with those lines blanked; the blocks' contents)."""
    prose, blocks, fence, block = [], [], None, []
    for line in text.splitlines():
        m = FENCE.match(line)
        if fence is None and m:
            fence, block = m.group(1), []
            prose.append("")
        elif (
            fence is not None
            and m
            and m.group(1)[0] == fence[0]
            and len(m.group(1)) >= len(fence)
            and not line.strip()[len(m.group(1)) :].strip()
        ):
            fence = None
            blocks.append("\n".join(block))
            prose.append("")
        elif fence is not None:
            block.append(line)
            prose.append("")
        else:
            prose.append(line)
    if fence is not None:
        blocks.append("\n".join(block))
    return "\n".join(prose), blocks


def slug(heading: str) -> str:
    """GitHub's anchor for a heading's text: the rendered text lower-cased, every character but letters,
    digits, spaces, hyphens and underscores dropped, spaces turned into hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link renders as its text
    text = text.replace("`", "").replace("*", "")
    text = re.sub(r"<[^>]+>", "", text).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading's anchor in a Markdown file, repeated slugs numbered as GitHub numbers them."""
    prose, _ = split_code(path.read_text())
    seen: dict[str, int] = {}
    out = set()
    for line in prose.splitlines():
        m = HEADING.match(line)
        if m:
            s = slug(m.group(2))
            out.add(s if s not in seen else f"{s}-{seen[s]}")
            seen[s] = seen.get(s, 0) + 1
    return out


def links(path: Path) -> list[str]:
    """The targets of the Markdown links (and images) of a file, outside code."""
    prose, _ = split_code(path.read_text())
    prose = CODE_SPAN.sub("code", prose)
    return [m.group("target").strip("<>") for m in LINK.finditer(prose)]


def broken_links(path: Path, root: Path = ROOT) -> list[str]:
    """Each relative link of ``path`` whose file, or whose heading, does not exist."""
    bad = []
    for target in links(path):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.IGNORECASE):  # http:, https:, mailto:, ...
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        where = f"{path.relative_to(root)}: ({target})"
        if not dest.is_relative_to(root.resolve()):
            bad.append(f"{where} points outside the repository")
        elif not dest.exists():
            bad.append(f"{where}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{where}: {dest.name} has no heading with anchor #{anchor}")
    return bad


def named_subcommands(path: Path) -> set[str]:
    """Every word after ``sami-ray`` in the file's code spans and fenced code blocks."""
    prose, blocks = split_code(path.read_text())
    code = [m.group(2) for m in CODE_SPAN.finditer(prose)] + blocks
    return {name for piece in code for name in SUBCOMMAND.findall(piece)}


def cli_subcommands() -> set[str]:
    from sami_ray.cli import _parser

    (sub,) = [a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return set(sub.choices)


def _doc_id(path: Path) -> str:
    return str(path.relative_to(ROOT))


@pytest.mark.parametrize("doc", DOCS, ids=_doc_id)
def test_every_relative_link_resolves(doc):
    assert doc.exists()
    assert broken_links(doc) == []


@pytest.mark.parametrize("doc", DOCS, ids=_doc_id)
def test_every_sami_ray_command_shown_is_a_subcommand_of_the_cli(doc):
    unknown = named_subcommands(doc) - cli_subcommands()
    assert not unknown, f"{_doc_id(doc)} shows `sami-ray {sorted(unknown)}`, which the CLI does not have"


def test_the_readme_is_short():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines, at most {README_MAX_LINES}"


def test_the_readme_lists_every_page_of_docs():
    listed = {t for t in links(ROOT / "README.md") if t.startswith("docs/") and "#" not in t}
    pages = {f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md")}
    assert pages <= listed, sorted(pages - listed)


def test_the_table_of_what_listens_is_where_the_exposure_tests_read_it():
    import sys

    sys.path.insert(0, str(ROOT / "tests"))
    from listening import readme_statement

    stated = readme_statement()
    assert {"gcs_server", "raylet", "dashboard", "Ray Client server"} <= set(stated)
    assert stated["gcs_server"]["local mode"] == {"loopback"}


# The checks themselves, on files written for them: each must find what it looks for.


def test_slugs_are_githubs():
    assert (
        slug("Quickstart (Python 3.11 and pip on a fresh machine)")
        == "quickstart-python-311-and-pip-on-a-fresh-machine"
    )
    assert (
        slug("Faults on several nodes (`tests/test_multinode.py`)") == "faults-on-several-nodes-teststest_multinodepy"
    )
    assert slug("(a) Generalisation — not reproduced at 400k") == "a-generalisation--not-reproduced-at-400k"
    assert slug("Where a job's results go") == "where-a-jobs-results-go"


def test_the_link_check_finds_a_missing_file_and_a_missing_heading(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "b.md").write_text("# Title\n\n## Same\n\n## Same\n\n```bash\n# not a heading\n```\n")
    doc = tmp_path / "a.md"
    doc.write_text(
        "[ok](docs/b.md#title) [ok](docs/b.md#same-1) [web](https://example.org/x) [self](#top)\n"
        "# Top\n[gone](docs/c.md) [no heading](docs/b.md#not-a-heading) `[in code](nowhere.md)`\n"
        "```\n[in a block](nowhere.md)\n```\n[out](../../outside.md)\n"
    )
    bad = broken_links(doc, root=tmp_path)
    assert len(bad) == 3, bad
    assert "docs/c.md" in bad[0] and "#not-a-heading" in bad[1] and "outside" in bad[2]


def test_the_command_check_reads_code_spans_and_blocks_only(tmp_path):
    doc = tmp_path / "a.md"
    doc.write_text(
        "Run `sami-ray train --config x` or\n`sami-ray\nsweep --reuse`; sami-ray prose is not code.\n"
        "```bash\nray job submit -- \\\n    sami-ray nosuch --grid g\n```\n"
        "`~/sami-ray-results`, `s3://b/sami-ray\nsami-ray fetch x` and `sami-ray: experiment results`\n"
    )
    assert named_subcommands(doc) == {"train", "sweep", "nosuch", "fetch"}
    assert "nosuch" in named_subcommands(doc) - cli_subcommands()
