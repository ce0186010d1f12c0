"""Where the tests find the repository and the shared real scans (read in place, never copied)."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
# ../shared beside the checkout: tests that read it skip when it is absent
SHARED_REAL = REPO.parent / "shared" / "data" / "real"
