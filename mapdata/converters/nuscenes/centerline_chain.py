"""Chaining of one frame's clipped lane centerlines into root-to-leaf paths (GT_SPEC nuScenes 4).

The rule's graph has a node per vertex rounded to 1 mm (GT frame), an edge along each
consecutive vertex pair of every clipped part, and an edge from the end of each kept incoming
record to this record's start and from this end to each kept outgoing record's start; nodes are
numbered in the order those edges are added. Its paths are computed exactly, but fast:

* node numbering and edge de-duplication are numpy sorts over all vertices at once;
* runs of pass-through nodes (in- and out-degree 1 not counting a self-loop, which never
  extends a simple path: a record's end on the next record's start is one) become one chain
  node each, so the shared walk (`lane_graph.root_to_leaf_paths`, `LaneGraph`'s order) sees
  only the junction structure. A chain can only be entered from the node before it, so a path
  is simple in the contracted graph exactly when it is simple in the full one, and roots,
  leaves and successor order are unchanged: the walk yields the same paths in the same order
  as on the full graph;
* the contracted graph is built with numpy (nodes numbered by first appearance, as
  `LaneGraph.add_edge` would) and the paths' vertices are gathered in one indexing pass.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mapdata.converters.lane_graph import MAX_PATHS, root_to_leaf_paths

GRID = 3  # decimals: vertices rounded to 1 mm


@dataclass(frozen=True)
class FrameLanes:
    """One frame's kept centerline records, in rule order, as their clipped parts' vertices.

    `coords` [V, 2] holds all vertices (GT frame) record by record, part by part; `part_of`
    [V] the part of each vertex; `record_of_part` [P] the position of each part's record;
    `links` the (tail record, head record) positions of every kept incoming/outgoing link,
    in insertion order: per record, its incoming links, then its outgoing links.
    `link_owner` [L] the record whose turn adds each link, `link_kind` 1 incoming, 2 outgoing.
    """

    coords: np.ndarray
    part_of: np.ndarray
    record_of_part: np.ndarray
    links: np.ndarray  # [L, 2] int
    link_owner: np.ndarray  # [L] int
    link_kind: np.ndarray  # [L] int


def _edges(lanes: FrameLanes) -> tuple[np.ndarray, np.ndarray]:
    """Tail and head vertex of every edge, in the order the rule adds them (repeats kept)."""
    part_of = lanes.part_of
    inner = np.flatnonzero(part_of[1:] == part_of[:-1])
    record_of_vertex = lanes.record_of_part[part_of]
    first_part = np.searchsorted(lanes.record_of_part, np.arange(lanes.record_of_part[-1] + 2))
    vertex_of_part = np.searchsorted(part_of, np.arange(len(lanes.record_of_part) + 1))
    start = vertex_of_part[first_part[:-1]]  # first vertex of each record's first part
    end = vertex_of_part[first_part[1:]] - 1  # last vertex of its last part
    tails = np.concatenate([inner, end[lanes.links[:, 0]]]).astype(np.int64)
    heads = np.concatenate([inner + 1, start[lanes.links[:, 1]]]).astype(np.int64)
    owner = np.concatenate([record_of_vertex[inner], lanes.link_owner])
    kind = np.concatenate([np.zeros(len(inner), np.int64), lanes.link_kind])
    sequence = np.arange(len(tails))
    order = np.lexsort((sequence, kind, owner))
    return tails[order], heads[order]


def _node_ids(millimetres: np.ndarray, visits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Node of every vertex (numbered by first visit) and the first vertex of each node.

    `millimetres` [V, 2] are the vertices on the 1 mm grid as integers (exact keys).
    """
    low = millimetres.min(axis=0)
    span = int(millimetres[:, 1].max() - low[1]) + 1
    key = (millimetres[:, 0] - low[0]) * span + (millimetres[:, 1] - low[1])
    _, group = np.unique(key, return_inverse=True)
    groups_by_visit, first_visit = np.unique(group[visits], return_index=True)
    rank = np.full(int(group.max()) + 1, -1, np.int64)
    order = np.argsort(first_visit)
    rank[groups_by_visit[order]] = np.arange(len(order))
    return rank[group], visits[first_visit[order]]


def _chains(
    passing: np.ndarray, successor: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chain structure of the pass-through nodes.

    Returns, per node, the first non-pass node reached by following successors from it
    (`exit`), and the pass-through nodes sorted chain by chain from head to last (`members`)
    with, per node, where its own chain's run ends in `members` (`run_end`, for heads).
    """
    count = len(passing)
    nodes = np.arange(count)
    members = np.flatnonzero(passing)
    linked = passing[successor[members]]  # the member's successor passes too
    if (successor[members[linked]] == members[linked] + 1).all():
        # The usual case: every chain is a run of consecutive nodes (numbered in vertex order).
        ends = np.flatnonzero(~linked) + 1
        run_end = np.zeros(count, np.int64)
        run_end[members] = np.repeat(ends, np.diff(np.r_[0, ends]))
        exit_node = nodes.copy()
        exit_node[members] = successor[members[run_end[members] - 1]]
        return exit_node, members, run_end
    step = np.where(passing, successor, nodes)
    last = np.where(passing & passing[step], step, nodes)  # last pass node of the chain
    distance = np.where(passing & passing[step], 1, 0)
    for _ in range(max(1, int(np.ceil(np.log2(count + 1))) + 1)):
        if (last[last] == last).all():
            break
        distance = distance + distance[last] * (last != nodes)
        last = last[last]
    exit_node = np.where(passing, successor[last], nodes)
    members = members[np.lexsort((-distance[members], last[members]))]
    run_end = np.zeros(count, np.int64)
    if len(members):
        chain_last = last[members]
        ends = np.r_[np.flatnonzero(chain_last[1:] != chain_last[:-1]) + 1, len(members)]
        run_end[members] = np.repeat(ends, np.diff(np.r_[0, ends]))
    return exit_node, members, run_end


def centerline_paths(lanes: FrameLanes, max_paths: int = MAX_PATHS) -> list[np.ndarray]:
    """Every root-to-leaf simple path of the frame's graph, as [K, 2] vertices (1 mm grid)."""
    if not len(lanes.coords):
        return []
    # np.round(x, 3) is rint(x * 1000) / 1000: the integers are exact keys of the rounded
    # vertices (and -0.0 and 0.0 share one, as in a dict of tuples).
    millimetres = np.rint(lanes.coords * 10.0**GRID)
    rounded = millimetres / 10.0**GRID
    tails, heads = _edges(lanes)
    visits = np.stack([tails, heads], axis=1).ravel()
    node_of_vertex, node_vertex = _node_ids(millimetres.astype(np.int64), visits)
    node_xy = rounded[node_vertex]
    count = len(node_vertex)
    u, v = node_of_vertex[tails], node_of_vertex[heads]
    _, first = np.unique(u * count + v, return_index=True)
    first.sort()
    u, v = u[first], v[first]
    # Self-loops (a record's end on the next one's start) never extend a simple path: a node
    # with one other predecessor and one other successor passes whether it has one or not (it
    # is never a root or a leaf either way).
    real = u != v
    out_degree = np.bincount(u[real], minlength=count)
    in_degree = np.bincount(v[real], minlength=count)
    successor = np.arange(count)
    successor[u[real]] = v[real]  # the only other successor where out-degree is 1
    passing = (in_degree == 1) & (out_degree == 1)
    exit_node, members, run_end = _chains(passing, successor)
    position = np.empty(count, np.int64)
    position[members] = np.arange(len(members))
    graph = _contracted(u, v, passing, exit_node)
    node_paths = root_to_leaf_paths(graph.successors, graph.in_degree, max_paths)
    if not node_paths:
        return []
    # Each path's vertices: its first node's own vertices, then per step the edge's chain
    # (if any) and the next node's own vertices, gathered from `source` in one pass.
    source = np.concatenate([members, np.arange(count)])
    own_start = np.where(graph.keys < count, len(members) + graph.keys, 0)
    own_length = np.ones(len(graph.keys), np.int64)
    chain_node = graph.keys >= count
    own_start[chain_node] = position[graph.keys[chain_node] - count]
    own_length[chain_node] = run_end[graph.keys[chain_node] - count] - own_start[chain_node]
    chain_edge = graph.chain_head >= 0
    edge_start = np.zeros(len(graph.chain_head), np.int64)
    edge_length = np.zeros(len(graph.chain_head), np.int64)
    edge_start[chain_edge] = position[graph.chain_head[chain_edge]]
    edge_length[chain_edge] = run_end[graph.chain_head[chain_edge]] - edge_start[chain_edge]
    nodes_flat = np.fromiter(itertools.chain.from_iterable(node_paths), np.int64)
    path_nodes = np.fromiter(map(len, node_paths), np.int64, len(node_paths))
    step = np.ones(len(nodes_flat), bool)
    step[np.cumsum(path_nodes[:-1])] = False  # the first node of a path has no step
    step[0] = False
    edge = graph.edge_of(nodes_flat[np.flatnonzero(step) - 1], nodes_flat[step])
    piece_start = np.stack([np.zeros(len(nodes_flat), np.int64), own_start[nodes_flat]], 1)
    piece_length = np.stack([np.zeros(len(nodes_flat), np.int64), own_length[nodes_flat]], 1)
    piece_start[step, 0] = edge_start[edge]
    piece_length[step, 0] = edge_length[edge]
    piece_start, piece_length = piece_start.ravel(), piece_length.ravel()
    total = np.cumsum(piece_length)
    offsets = np.arange(total[-1]) - np.repeat(total - piece_length, piece_length)
    vertices = source[np.repeat(piece_start, piece_length) + offsets]
    xy = node_xy[vertices]
    path_end = total[2 * np.cumsum(path_nodes) - 1]
    return [xy[a:b] for a, b in zip([0, *path_end[:-1].tolist()], path_end.tolist(), strict=True)]


@dataclass(frozen=True)
class ContractedGraph:
    """The contracted graph with insertion-ordered nodes and successors (`LaneGraph` order).

    `keys` [N] is each node's key: a non-pass node of the full graph (< count), or count +
    head for a chain that keeps a node of its own; `chain_head` [E] the chain an edge runs
    along (-1: none); `edge_key` [E] sorted tail * N + head keys of the edges, `edge_row` their
    rows.
    """

    keys: np.ndarray
    successors: list[list[int]]
    in_degree: list[int]
    chain_head: np.ndarray
    edge_key: np.ndarray
    edge_row: np.ndarray

    def edge_of(self, tails: np.ndarray, heads: np.ndarray) -> np.ndarray:
        """The edge row of each (tail, head) node pair (edges that exist)."""
        found = np.searchsorted(self.edge_key, tails * len(self.keys) + heads)
        return self.edge_row[found]


def _contracted(
    u: np.ndarray, v: np.ndarray, passing: np.ndarray, exit_node: np.ndarray
) -> ContractedGraph:
    """The graph on the non-pass nodes with each chain as an edge b -> exit.

    Where one node has several routes to the same node (chains or a direct edge), each chain
    among them keeps a node of its own (b -> chain -> exit) so the routes stay distinct. Edges
    are added row by row (tail-sorted, stable), nodes numbered by first appearance, as
    `LaneGraph.add_edge` would.
    """
    count = len(passing)
    by_tail = np.argsort(u, kind="stable")
    tails, heads = u[by_tail], v[by_tail]
    keep = ~passing[tails]
    tails, heads = tails[keep], heads[keep]
    chained = passing[heads]
    targets = np.where(chained, exit_node[heads], heads)
    pair = tails * count + targets
    _, inverse, counts = np.unique(pair, return_inverse=True, return_counts=True)
    own_node = chained & (counts[inverse] > 1)
    repeats = 1 + own_node
    row = np.repeat(np.arange(len(tails)), repeats)
    second = np.zeros(len(row), bool)  # the chain -> exit edge of a chain with its own node
    second[np.cumsum(repeats)[own_node] - 1] = True
    own = own_node[row]
    tail_key = np.where(second, count + heads[row], tails[row])
    head_key = np.where(own & ~second, count + heads[row], targets[row])
    chain_head = np.where(chained[row] & ~own, heads[row], -1)
    key_sequence = np.stack([tail_key, head_key], 1).ravel()
    keys, first, inverse = np.unique(key_sequence, return_index=True, return_inverse=True)
    rank = np.empty(len(keys), np.int64)
    rank[np.argsort(first)] = np.arange(len(keys))
    ends = rank[inverse].reshape(-1, 2)
    size = len(keys)
    edge_key = ends[:, 0] * size + ends[:, 1]
    _, first_edge = np.unique(edge_key, return_index=True)  # a repeated edge changes nothing
    first_edge.sort()
    ends, chain_head, edge_key = ends[first_edge], chain_head[first_edge], edge_key[first_edge]
    by_node = np.argsort(ends[:, 0], kind="stable")
    bounds = np.searchsorted(ends[by_node, 0], np.arange(size + 1)).tolist()
    successor_list = ends[by_node, 1].tolist()
    sorted_keys = np.argsort(edge_key)
    return ContractedGraph(
        keys=keys[np.argsort(rank)],
        successors=[successor_list[a:b] for a, b in itertools.pairwise(bounds)],
        in_degree=np.bincount(ends[:, 1], minlength=size).tolist(),
        chain_head=chain_head,
        edge_key=edge_key[sorted_keys],
        edge_row=sorted_keys,
    )


def frame_lanes(
    coords: np.ndarray,
    part_of: np.ndarray,
    record_of_part: np.ndarray,
    incoming: Sequence[Sequence[int]],
    outgoing: Sequence[Sequence[int]],
) -> FrameLanes:
    """A frame's chaining input from its parts' vertices and its records' links (positions
    among the kept records; links to records not kept must already be dropped)."""
    tails: list[int] = []
    heads: list[int] = []
    owners: list[int] = []
    kinds: list[int] = []
    for record, (preds, succs) in enumerate(zip(incoming, outgoing, strict=True)):
        for pred in preds:
            tails.append(pred)
            heads.append(record)
            owners.append(record)
            kinds.append(1)
        for succ in succs:
            tails.append(record)
            heads.append(succ)
            owners.append(record)
            kinds.append(2)
    return FrameLanes(
        coords=np.asarray(coords, np.float64),
        part_of=np.asarray(part_of, np.int64),
        record_of_part=np.asarray(record_of_part, np.int64),
        links=np.array([tails, heads], np.int64).T.reshape(-1, 2),
        link_owner=np.array(owners, np.int64),
        link_kind=np.array(kinds, np.int64),
    )
