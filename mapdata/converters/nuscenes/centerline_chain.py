"""Frames' clipped lane centerlines chained into root-to-leaf paths (docs/gt_rules.md, nuScenes 4).

Each frame's graph has a node per vertex rounded to 1 mm (GT frame), an edge along each
consecutive vertex pair of every clipped part, and an edge from the end of each kept incoming
record to this record's start and from this end to each kept outgoing record's start; nodes are
numbered in the order those edges are added. Its paths are computed exactly, but fast:

* a scene's frames are chained in one batch: their graphs are disjoint parts of one graph
  (a node key includes the frame), numbered frame by frame, so every numpy step below runs
  once per batch and a frame's paths are those of its graph alone;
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
from dataclasses import dataclass

import numpy as np

from mapdata.converters.lane_graph import MAX_PATHS, PathLimitError, root_to_leaf_paths

GRID = 3  # decimals: vertices rounded to 1 mm


@dataclass(frozen=True)
class FrameLanes:
    """The kept centerline records of a batch of frames (each frame its own graph), rule order.

    `coords` [V, 2] holds all vertices (each in its frame's GT frame) record by record, part
    by part; `part_of` [V] the part of each vertex, `record_of_part` [P] the record of each
    part and `frame_of_record` [R] the frame of each record (all three non-decreasing);
    `incoming` [Li, 2] the kept (predecessor, record) links and `outgoing` [Lo, 2] the kept
    (record, successor) links, each grouped by record in the order of the record's link list.
    `frames` is the batch size (frames without records have no paths).
    """

    coords: np.ndarray
    part_of: np.ndarray
    record_of_part: np.ndarray
    frame_of_record: np.ndarray
    incoming: np.ndarray
    outgoing: np.ndarray
    frames: int


def _edges(lanes: FrameLanes) -> tuple[np.ndarray, np.ndarray]:
    """Tail and head vertex of every edge, in the order the rule adds them (repeats kept):
    record by record, its parts' vertex pairs, then its incoming, then its outgoing links."""
    part_of = lanes.part_of
    inner = np.flatnonzero(part_of[1:] == part_of[:-1])
    first_part = np.searchsorted(lanes.record_of_part, np.arange(len(lanes.frame_of_record) + 1))
    vertex_of_part = np.searchsorted(part_of, np.arange(len(lanes.record_of_part) + 1))
    start = vertex_of_part[first_part[:-1]]  # first vertex of each record's first part
    end = vertex_of_part[first_part[1:]] - 1  # last vertex of its last part
    incoming, outgoing = lanes.incoming, lanes.outgoing
    tails = np.concatenate([inner, end[incoming[:, 0]], end[outgoing[:, 0]]])
    heads = np.concatenate([inner + 1, start[incoming[:, 1]], start[outgoing[:, 1]]])
    turn = np.concatenate(  # record * 3 + (0 own vertices, 1 incoming, 2 outgoing)
        [
            3 * lanes.record_of_part[part_of[inner]],
            3 * incoming[:, 1] + 1,
            3 * outgoing[:, 0] + 2,
        ]
    )
    order = np.argsort(turn, kind="stable")
    return tails[order], heads[order]


def _node_ids(
    millimetres: np.ndarray, frame_of_vertex: np.ndarray, frames: int, visits: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Node of every vertex (numbered by first visit) and the first vertex of each node.

    `millimetres` [V, 2] are the vertices on the 1 mm grid as integers (exact keys); vertices
    of different frames are different nodes.
    """
    low = millimetres.min(axis=0)
    span = millimetres.max(axis=0) - low + 1
    if frames * int(span[0]) * int(span[1]) >= 2**62:
        raise ValueError(
            f"{frames} frames over a {span[0]} x {span[1]} mm extent do not fit int64 vertex "
            "keys: chain fewer frames at once"
        )
    key = (frame_of_vertex * span[0] + (millimetres[:, 0] - low[0])) * span[1] + (
        millimetres[:, 1] - low[1]
    )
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


def centerline_paths(lanes: FrameLanes, max_paths: int = MAX_PATHS) -> list[list[np.ndarray]]:
    """Every root-to-leaf simple path of each frame's graph, as [K, 2] vertices (1 mm grid).

    The frames' graphs are disjoint parts of one graph whose nodes are numbered frame by
    frame, so one pass of numpy calls serves the whole batch and each frame's paths are the
    ones (and in the order) its graph alone would give. More than `max_paths` paths in one
    frame raise `PathLimitError` with that frame's index.
    """
    if not len(lanes.coords):
        return [[] for _ in range(lanes.frames)]
    # np.round(x, 3) is rint(x * 1000) / 1000: the integers are exact keys of the rounded
    # vertices (and -0.0 and 0.0 share one, as in a dict of tuples).
    millimetres = np.rint(lanes.coords * 10.0**GRID)
    rounded = millimetres / 10.0**GRID
    frame_of_vertex = lanes.frame_of_record[lanes.record_of_part[lanes.part_of]]
    tails, heads = _edges(lanes)
    visits = np.stack([tails, heads], axis=1).ravel()
    node_of_vertex, node_vertex = _node_ids(
        millimetres.astype(np.int64), frame_of_vertex, lanes.frames, visits
    )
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
    node_paths, paths_per_frame = _walk(
        graph, frame_of_vertex[node_vertex], count, lanes.frames, max_paths
    )
    if not node_paths:
        return [[] for _ in range(lanes.frames)]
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
    path_end = total[2 * np.cumsum(path_nodes) - 1].tolist()
    paths = [xy[a:b] for a, b in zip([0, *path_end[:-1]], path_end, strict=True)]
    bounds = np.cumsum([0, *paths_per_frame]).tolist()
    return [paths[a:b] for a, b in itertools.pairwise(bounds)]


def _walk(
    graph: ContractedGraph, frame_of_node: np.ndarray, count: int, frames: int, max_paths: int
) -> tuple[list[list[int]], list[int]]:
    """The contracted graph's paths, frame by frame (its nodes are numbered frame by frame),
    and the number of paths of each frame; the bound holds per frame."""
    keys = graph.keys
    frame_of_key = frame_of_node[np.where(keys < count, keys, keys - count)]
    bounds = np.searchsorted(frame_of_key, np.arange(frames + 1)).tolist()
    node_paths: list[list[int]] = []
    paths_per_frame: list[int] = []
    for frame, (first, stop) in enumerate(itertools.pairwise(bounds)):
        try:
            found = root_to_leaf_paths(
                graph.successors, graph.in_degree, max_paths, range(first, stop)
            )
        except PathLimitError:
            raise PathLimitError(max_paths, frame) from None
        node_paths.extend(found)
        paths_per_frame.append(len(found))
    return node_paths, paths_per_frame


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
