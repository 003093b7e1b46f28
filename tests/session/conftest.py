import shutil
import warnings

import pytest

from drivers.errors import DeviceFault
from fesapp.demo import open_demo_store
from fesapp.session.setup import SessionConfig, build_session


@pytest.fixture(scope="session")
def demo_template(tmp_path_factory):
    """One demo database made for the whole run (migrations and seeding cost about a second);
    each test gets a copy of its file."""
    path = tmp_path_factory.mktemp("demo-template") / "demo.db"
    store, _, _ = open_demo_store(f"sqlite:///{path}")
    store.close()
    return path


@pytest.fixture
def demo(tmp_path, demo_template):
    shutil.copyfile(demo_template, tmp_path / "demo.db")
    store, actor, patient_id = open_demo_store(f"sqlite:///{tmp_path}/demo.db")
    yield store, actor, patient_id
    store.close()


@pytest.fixture
def make_runner(demo, request):
    runners = []

    def make(**config):
        if config.get("realtime") or config.get("hardware", "mock") != "mock":
            assert request.node.get_closest_marker("rt"), (
                "a session on the real clock: mark the test `rt` (tests/conftest.py)"
            )
        store, actor, patient_id = demo
        try:
            runner = build_session(store, actor, patient_id, SessionConfig(**config))
        except DeviceFault as exc:  # real clock: the devices' handshake late on a loaded machine
            # (an answer late, or an MTi silent for more than 50 ms during the rest-pose
            # zeroing: CI, ImuStale at 63 ms)
            late = any(word in str(exc) for word in ("Timeout", "ImuStale"))
            if not config.get("realtime") or not late:
                raise
            warnings.warn(f"session built again after: {exc}", stacklevel=2)
            runner = build_session(store, actor, patient_id, SessionConfig(**config))
        runners.append(runner)
        return runner

    yield make
    for r in runners:
        r.close()
