"""The journal resumes a killed run: a torn last line is dropped, another run's settings meet the
chosen policy."""

from __future__ import annotations

import pytest

from dfgat.files.journal import Journal
from dfgat.files.settings import SettingsMismatchError


def test_the_journal_resumes_drops_a_torn_line_and_follows_its_mismatch_policy(tmp_path):
    path = tmp_path / "records.jsonl"
    journal = Journal(path, {"methods": ["dfgat"], "seed": 0}, "evaluation")
    assert journal.resume() == [] and journal.differences() == {}
    with journal.appending() as append:
        append({"pair": [0, 1, 2]})
        append({"pair": [0, 2, 3]})
    with open(path, "a") as handle:
        handle.write('{"pair": [0, 3')  # a kill in the middle of a line
    assert journal.resume() == [{"pair": [0, 1, 2]}, {"pair": [0, 2, 3]}]
    with journal.appending() as append:  # the torn line is cut off before appending
        append({"pair": [0, 3, 4]})
    assert [r["pair"] for r in journal.resume()] == [[0, 1, 2], [0, 2, 3], [0, 3, 4]]

    other = Journal(path, {"methods": ["dfgat", "fpfh_ransac"], "seed": 0}, "evaluation")
    assert other.differences() == {"methods": (["dfgat"], ["dfgat", "fpfh_ransac"])}
    with pytest.raises(
        SettingsMismatchError, match=r"records.jsonl: .* other settings \(methods: stored \['dfgat'\]"
    ):
        other.resume("refuse")
    with pytest.raises(SettingsMismatchError):
        with other.appending():
            pass
    assert len(journal.resume()) == 3  # a refusal loses nothing
    with pytest.raises(ValueError, match="on_mismatch='keep'"):
        other.resume("keep")
    assert other.resume("restart") == [] and not path.exists()
