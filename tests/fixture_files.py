"""Where the repo's own test files are (not a test module): ``TEST_DATA`` is ``tests/data``."""

from pathlib import Path

TEST_DATA = Path(__file__).resolve().parent / "data"
