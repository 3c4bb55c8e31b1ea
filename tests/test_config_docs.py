"""docs/configuration.md is generated from the settings' declarations: it must be current."""

from companion.config_docs import OUTPUT, SECTIONS, TEMPLATE, render
from sensors.config import declared


def test_the_configuration_reference_is_current():
    expected = render(TEMPLATE.read_text())
    assert OUTPUT.read_text() == expected, (
        "docs/configuration.md is stale: python -m companion.config_docs > docs/configuration.md"
    )


def test_every_declared_section_has_its_table_in_the_template():
    template = TEMPLATE.read_text()
    for name, classes in SECTIONS.items():
        assert f"<!-- settings: {name} -->" in template
        assert all(declared(cls) for cls in classes)
