"""The kinematic tree: a minimum spanning forest over body pairs, rooted at the static body."""

from __future__ import annotations

__all__ = ["kinematic_tree"]


def kinematic_tree(
    nodes: list[int], costs: dict[tuple[int, int], float], tie: float = 0.0, root: int = 0
) -> list[tuple[int, int]]:
    """Minimum spanning forest by Prim's algorithm, grown from ``root`` and ties to the shallower.

    Among the frontier edges whose cost is within ``tie`` of the cheapest, the one whose parent is
    shallowest wins (then the lower ids), so a door that is rigid to both the static body and a
    still drawer hangs on the static body. Bodies unreachable through allowed edges form their own
    trees, each rooted at its lowest id.

    Args:
        nodes: body ids.
        costs: allowed undirected edges (i, j) -> cost >= 0; missing pairs are not connected
            (only disconnected links).
        tie: cost difference (nats) treated as a tie.
        root: the root of the first tree (the static body).

    Returns:
        (parent, child) edges, oriented away from the roots, in the order they were added.
    """
    adj: dict[int, list[tuple[int, float]]] = {n: [] for n in nodes}
    for (i, j), c in costs.items():
        if i in adj and j in adj:
            adj[i].append((j, c))
            adj[j].append((i, c))
    remaining = sorted(nodes)
    depth: dict[int, int] = {}
    edges: list[tuple[int, int]] = []
    start = root if root in adj else (remaining[0] if remaining else None)
    while start is not None:
        depth[start] = 0
        remaining.remove(start)
        while True:
            frontier = [
                (c, depth[u], u, v)
                for u in depth
                for v, c in adj[u]
                if v not in depth
            ]
            if not frontier:
                break
            best = min(f[0] for f in frontier)
            near = [f for f in frontier if f[0] <= best + tie]
            _, d, u, v = min(near, key=lambda f: (f[1], f[0], f[2], f[3]))
            depth[v] = d + 1
            remaining.remove(v)
            edges.append((u, v))
        start = remaining[0] if remaining else None
    return edges
