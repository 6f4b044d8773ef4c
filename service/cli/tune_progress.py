"""The auto-tune's progress bar (tqdm): chunks done across the whole job, the best cost so far beside it."""
from __future__ import annotations

from typing import Any

from sim.studies.autotune import Progress


class TuneProgressBar:
    """``chunk`` is the cluster's per-chunk callback (done, total within the batch); ``batch`` the tuner's."""

    def __init__(self, candidates: int, chunks_per_candidate: int, disable: bool = False) -> None:
        from tqdm import tqdm
        self.per_candidate = chunks_per_candidate
        self.base = 0                                  # chunks of the candidates evaluated before this batch
        self.bar: Any = tqdm(total=candidates * chunks_per_candidate, unit="chunk", desc="tune",
                             disable=disable or None, dynamic_ncols=True)

    def chunk(self, done: int, _total: int) -> None:
        self.bar.n = self.base + done
        self.bar.refresh()

    def batch(self, pr: Progress) -> None:
        self.base = self.bar.n = pr.done * self.per_candidate
        if pr.best is not None:
            self.bar.set_postfix_str(f"best cost {pr.best.cost:.3f} (candidate {pr.best.number})")
        self.bar.refresh()

    def close(self) -> None:
        self.bar.close()
