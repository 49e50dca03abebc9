"""Docs stay true: the generated parameter table matches the firmware's table."""
from gcs_tools import docgen


def test_mavlink_doc_param_table_is_current():
    text = docgen.DOC.read_text()
    assert docgen.render(text) == text, "run: python -m gcs_tools.docgen"
    assert "`ATT_POLE`" in text
