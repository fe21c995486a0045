"""Whether this bench's device configuration is commissioned, and the gate that follows.

A commissioning record (``Store.add_commissioning``) is written when a ``commission``
procedure ends (``passed``/``failed``) or when the technician overrides with a reason
(``overridden``). It is for one *device configuration*: ``Config.devices_hash`` (the rig,
whether simulated, and the whole ``[devices]`` section), so re-wiring the bench to
another port, station or register map asks for a new commissioning.

The gate (decision): on a real bench manual, auto and every procedure but ``commission``
itself are refused until the newest record for the current hash is ``passed`` or
``overridden``. The simulated bench is never gated (it is the default that must always
start), but its state is shown the same way and it can be commissioned, which is how the
whole flow is tested.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from control.text import Msg

if TYPE_CHECKING:
    from app.config import Config
    from app.engine.store import Store

#: Procedures a real bench runs before it is commissioned.
UNGATED = ("commission",)


@dataclass(frozen=True)
class CommissioningState:
    """``state``: ``passed``, ``overridden``, ``failed`` or ``none`` (never commissioned
    with this device configuration)."""

    state: str
    devices_hash: str
    simulated: bool
    at: str | None = None
    run_id: str | None = None
    reason: str | None = None
    operator: str | None = None

    @property
    def allows_runs(self) -> bool:
        return self.simulated or self.state in ("passed", "overridden")

    def refusal(self) -> Msg:
        """Why a run is refused (the CLI and the TUI show it, each in its language)."""
        if self.state == "failed":
            return Msg("commissioning: this bench failed its last commissioning (run "
                       "{run_id}) with its device configuration; commission it (F5, procedure "
                       "commission, or 'fertibench commission'), or override with "
                       "'fertibench commission --override REASON'", run_id=self.run_id)
        return Msg("commissioning: this bench has not been commissioned with its device "
                   "configuration; commission it (F5, procedure commission, or 'fertibench "
                   "commission'), or override with 'fertibench commission --override REASON'")

    def to_dict(self, in_progress: str | None = None) -> dict[str, Any]:
        """``in_progress``: the run id of a commissioning running now."""
        return {"state": self.state, "in_progress": in_progress, "devices_hash": self.devices_hash,
                "simulated": self.simulated, "allows_runs": self.allows_runs,
                "at": self.at, "run_id": self.run_id, "reason": self.reason,
                "operator": self.operator}


def current(store: Store, cfg: Config) -> CommissioningState:
    """The state of ``cfg``'s device configuration from the newest record."""
    digest = cfg.devices_hash
    rows = store.commissioning(cfg.bench.name, digest)
    if not rows:
        return CommissioningState("none", digest, cfg.bench.simulated)
    r = rows[0]
    return CommissioningState(r.state, digest, cfg.bench.simulated, r.created_at, r.run_id,
                              r.reason, r.operator)


def check_gate(state: CommissioningState, kind: str) -> None:
    """``ValueError`` (the refusal) when a run of ``kind`` may not start."""
    if kind not in UNGATED and not state.allows_runs:
        raise ValueError(state.refusal())
