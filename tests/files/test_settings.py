"""How two runs' settings differ, in entries and in one line."""

from __future__ import annotations

from dfgat.files.settings import describe_differences, settings_differences


def test_differences_name_every_disagreeing_entry_and_cut_long_values():
    stored = {"seed": 0, "methods": ["dfgat"], "only_stored": 1}
    requested = {"seed": 0, "methods": ["dfgat", "icp"], "only_requested": "x" * 400}
    differences = settings_differences(stored, requested)
    assert differences == {
        "methods": (["dfgat"], ["dfgat", "icp"]),
        "only_requested": (None, "x" * 400),
        "only_stored": (1, None),
    }
    line = describe_differences(differences, limit=10)
    assert line == (
        "methods: stored ['dfgat'], now ['dfgat', ...; only_requested: stored None, now 'xxxxxxxxx...; "
        "only_stored: stored 1, now None"
    )
    assert settings_differences(stored, dict(stored)) == {}


def test_an_entry_only_one_side_holds_is_a_difference():
    """A journal key is compared over every entry either side holds, not only the shared ones: a
    setting added to (or missing from) a run makes it another run."""
    stored = {"weights": "shipped", "methods": ["dfgat"]}
    assert settings_differences(stored, {**stored, "robustness": True}) == {"robustness": (None, True)}
    assert settings_differences({**stored, "robustness": True}, stored) == {"robustness": (True, None)}
    assert settings_differences(stored, dict(stored)) == {}
