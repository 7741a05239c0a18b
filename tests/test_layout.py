"""The test folders have no __init__.py, so pytest imports each test module by its file
name alone: two test modules with one basename stop the whole collection."""

from collections import Counter
from pathlib import Path


def test_every_test_module_has_its_own_basename():
    names = Counter(p.name for p in Path(__file__).parent.rglob("test_*.py"))
    assert [n for n, k in names.items() if k > 1] == []
