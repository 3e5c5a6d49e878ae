"""tests/conftest.py: the suite's own settings, checked on what was collected."""

from __future__ import annotations

from hypothesis import settings


def test_no_property_test_has_a_deadline(request):
    """A per-example wall-clock deadline fails for a loaded machine, not for the code: every
    collected property test runs with none, whatever its own @settings says."""
    given = [item for item in request.session.items
             if getattr(getattr(item, "obj", None), "is_hypothesis_test", False)]
    assert settings.default.deadline is None
    with_deadline = [item.nodeid for item in given
                     if item.obj._hypothesis_internal_use_settings.deadline is not None]
    assert with_deadline == []
