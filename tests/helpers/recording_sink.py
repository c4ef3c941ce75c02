"""A run-log sink that keeps every batch the daemon hands it, in memory, for the tests of what
the loop logs and when."""

from __future__ import annotations

from typing import Any


class RecordingSink:
    """Keeps each batch of records handed over, in order; never drops one."""

    def __init__(self) -> None:
        self.batches: list[list[Any]] = []
        self.drops = 0

    def put(self, record: Any) -> bool:
        return self.put_batch([record])

    def put_batch(self, records: list[Any]) -> bool:
        self.batches.append(list(records))
        return True

    def keep_off_cpus(self, cpus: object) -> str | None:
        return None

    def close(self, summary: Any = None) -> None:
        pass
