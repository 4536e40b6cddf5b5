"""Union-find over the integers ``0..n-1`` (path halving), shared by component labels, graph joins and team grouping."""

from __future__ import annotations


class DisjointSets:
    """``find`` returns a set's representative; ``union(a, b)`` hangs ``a``'s set under ``b``'s and says if they differed."""

    def __init__(self, n: int):
        self.parent = list(range(n))

    def find(self, x: int) -> int:
        parent = self.parent
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    def union(self, a: int, b: int) -> bool:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        self.parent[ra] = rb
        return True
