"""Where the tests find the repository and the shared real scans (read in place, never copied)."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
# ../shared beside the checkout: tests that read it skip when it is absent
SHARED_REAL = REPO.parent / "shared" / "data" / "real"


def every_file(folder: Path) -> dict[str, bytes]:
    """Every file under `folder` by its relative name -> its bytes: what "left as it was" compares."""
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()
    }
