"""Docs stay true: the generated parameter table matches the firmware's table, the modules they
name exist, and they point nowhere outside the repository."""
import re
from pathlib import Path

from gcs_tools import docgen


def test_mavlink_doc_param_table_is_current():
    text = docgen.DOC.read_text()
    assert docgen.render(text) == text, "run: python -m gcs_tools.docgen"
    assert "`ATT_POLE`" in text

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md", ROOT / "CHANGELOG.md"]
CODE_PATH = re.compile(r"`((?:simlink|fc_firmware|sitl_plant|gcs_tools|tests|bench)/[\w/]+\.(?:py|toml))`")


def test_every_code_path_the_docs_name_exists():
    """A doc that names a module names one that is there (modules move; the docs move with them)."""
    missing = [(d.name, p) for d in DOCS if d.name != "CHANGELOG.md"
               for p in CODE_PATH.findall(d.read_text()) if not (ROOT / p).exists()]
    assert not missing


def test_docs_stand_alone():
    """Users who clone the project have nothing outside it: no doc points outside the repo."""
    for d in DOCS:
        text = d.read_text()
        outside = "shared" + "/"             # the project's design notes live outside the repository
        assert outside not in text, d.name


def test_the_product_is_described_not_the_tracker():
    """Docs, code, scenarios and tests say what the product does, never which tracker entry asked
    for it (the CHANGELOG may)."""
    tracker = re.compile(r"\b" + "is" + r"sue #?\d+", re.IGNORECASE)
    files = [p for pattern in ("**/*.py", "**/*.md", "**/*.toml") for p in ROOT.glob(pattern)
             if p.name != "CHANGELOG.md" and ".git" not in p.parts and "build" not in p.parts]
    found = [(str(p.relative_to(ROOT)), m.group(0)) for p in files for m in tracker.finditer(p.read_text(errors="replace"))]
    assert not found
