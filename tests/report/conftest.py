from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.report.builders import FixedSession, build

EPOCH = "1767225600"  # 2026-01-01T00:00:00Z


@pytest.fixture(scope="module")
def fixed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FixedSession]:
    session = build(tmp_path_factory.mktemp("store") / "store.db")
    yield session
    session.store.close()


@pytest.fixture
def epoch(monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    return EPOCH
