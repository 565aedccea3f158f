"""Stage 2's DAgger-style aggregation buffer: the samples of the last N collected batches.

A ring of N batch slots, allocated at the first batch and written in place (no per-iteration copy
of the whole buffer). With N = 1 it keeps nothing and hands the batch straight back.
"""

from __future__ import annotations

import torch


class BatchRing:
    """Keeps the last ``slots`` batches of equally sized tensors (the oldest overwritten first)."""

    def __init__(self, slots: int) -> None:
        self.slots = max(1, int(slots))
        self.store: tuple[torch.Tensor, ...] | None = None
        self._filled = self._next = 0

    def add(self, *batch: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Add one batch; returns the filled part of the buffer (views, in slot order)."""
        if self.slots == 1:
            return batch
        size = batch[0].shape[0]
        if self.store is None:
            self.store = tuple(torch.empty((self.slots * size,) + t.shape[1:], dtype=t.dtype) for t in batch)
        start = self._next * size
        for store, t in zip(self.store, batch):
            store[start : start + size] = t
        self._next = (self._next + 1) % self.slots
        self._filled = min(self._filled + 1, self.slots)
        return tuple(store[: self._filled * size] for store in self.store)

    def state_dict(self) -> dict:
        """The ring's contents and position (for an exact resume; empty with one slot)."""
        if self.slots == 1 or self.store is None:
            return {}
        return {"store": list(self.store), "filled": self._filled, "next": self._next}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` (an empty dict leaves the ring empty)."""
        if not state:
            return
        if len(state["store"][0]) % self.slots:
            raise ValueError(f"replay ring state of {len(state['store'][0])} samples does not fit {self.slots} slots")
        self.store = tuple(state["store"])
        self._filled, self._next = int(state["filled"]), int(state["next"])
