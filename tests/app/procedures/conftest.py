"""Fixtures of the procedure tests: a store and procedures on the fake context."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from app.engine.procedures import create, options_for, run_meta
from app.engine.store import Store
from tests.app.procedures.fake_ctx import FakeContext


@pytest.fixture
def store(tmp_path):
    with Store(tmp_path / "fertibench.sqlite") as s:
        yield s


@pytest.fixture
def make(store) -> Callable[..., tuple[Any, FakeContext]]:
    """``make(name, options_dict, run_id=..., **fake_context_kwargs)`` -> (proc, ctx)."""

    def build(name: str, options: dict[str, Any] | None = None, *, run_id: str = "R-1",
              **ctx_kwargs: Any) -> tuple[Any, FakeContext]:
        opts = options_for(name, options)
        store.create_run(run_id, name, rig="granular", config_hash="cfg-test", seed=1,
                         operator="tester", material="urea", meta=run_meta(name, opts))
        return create(name, store, run_id), FakeContext(store, **ctx_kwargs)

    return build
