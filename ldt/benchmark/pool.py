"""One machine's cells as one pool (`--executor local`): a cell starts as soon as a worker is free and what it
reads is done, so no wave waits for its slowest cell while a core idles.

datatrove's local executor hands its ranks to its workers in rank order, each to the next free worker. The ranks
are therefore the order in which a list schedule of the workers would start the cells (ready cell with the longest
path of cost to the end first, as Hu's / HLFET scheduling does): a topological order, so a task whose rank comes
before its dependency has finished waits on one that a worker is already running, never on one still queued (the
earliest unfinished rank always has its dependencies done), and the pool cannot deadlock. No datatrove executor
schedules by dependencies within one run, hence this module.
"""

from __future__ import annotations

import heapq
import math
import time

POLL_S = 2.0  # how often a waiting task reads the ledger (a cell runs for minutes to hours)


def pool_order(cells: list, workers: int, costs: dict[str, float] | None = None) -> list:
    """`cells` in the order `workers` would start them under a list schedule by each cell's cost (`costs[id]`,
    e.g. estimated CPU-seconds, else its weight; an infinite weight: before everything it leads to)."""
    ids = {c.id: c for c in cells}
    finite = [c.weight for c in cells if math.isfinite(c.weight)]
    top = (max(finite) if finite else 1.0) * 10 + 1

    def cost(c) -> float:
        w = (costs or {}).get(c.id, c.weight)
        return w if math.isfinite(w) else top

    after: dict[str, list[str]] = {cid: [] for cid in ids}
    for c in cells:
        for d in c.deps:
            if d in ids:
                after[d].append(c.id)
    level: dict[str, float] = {}
    for cid in reversed(_topological(cells, ids)):  # the longest path of cost from each cell to the end
        level[cid] = cost(ids[cid]) + max((level[s] for s in after[cid]), default=0.0)
    waiting = {c.id: sum(d in ids for d in c.deps) for c in cells}
    rank = {c.id: i for i, c in enumerate(cells)}
    ready = [(-level[cid], rank[cid], cid) for cid, n in waiting.items() if n == 0]
    heapq.heapify(ready)
    running: list[tuple[float, int, str]] = []
    now, order = 0.0, []
    while ready or running:
        while ready and len(running) < max(1, workers):
            _, i, cid = heapq.heappop(ready)
            order.append(ids[cid])
            heapq.heappush(running, (now + cost(ids[cid]), i, cid))
        now, _, done = heapq.heappop(running)
        for s in after[done]:
            waiting[s] -= 1
            if waiting[s] == 0:
                heapq.heappush(ready, (-level[s], rank[s], s))
    return order


def _topological(cells: list, ids: dict) -> list[str]:
    seen, out = set(), []

    def visit(cid: str) -> None:
        if cid in seen:
            return
        seen.add(cid)
        for d in ids[cid].deps:
            if d in ids:
                visit(d)
        out.append(cid)

    for c in cells:
        visit(c.id)
    return out


def wait_for(cell, ledger, failed, pool: frozenset[str]) -> None:
    """Return once every dependency of `cell` that is in this pool is recorded done, or one of them has failed
    (`failed(cell_id)`: its failure record, then the caller refuses `cell` as blocked)."""
    while True:
        pending = [d for d in cell.deps if d in pool and not ledger.done(d)]
        if not pending or any(failed(d) is not None for d in pending):
            return
        time.sleep(POLL_S)


__all__ = ["pool_order", "wait_for", "POLL_S"]
