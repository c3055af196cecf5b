"""The shared lane graph: root-to-leaf simple paths equal networkx's and a brute force, in order."""

from __future__ import annotations

import itertools

import networkx as nx
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapdata.converters.lane_graph import MAX_PATHS, LaneGraph, PathLimitError
from mapdata.errors import MapDataError

Edge = tuple[int, int]


@st.composite
def edge_lists(draw: st.DrawFn, acyclic: bool) -> list[Edge]:
    """Random edges on up to 8 nodes, repeats and (unless acyclic) cycles and self-loops."""
    count = draw(st.integers(2, 8))
    labels = draw(st.permutations(range(100, 100 + count)))  # insertion order != label order
    node = st.integers(0, count - 1)
    pairs = draw(st.lists(st.tuples(node, node), min_size=1, max_size=20))
    if acyclic:
        pairs = [(min(a, b), max(a, b)) for a, b in pairs if a != b] or [(0, 1)]
    return [(labels[a], labels[b]) for a, b in pairs]


def ours(edges: list[Edge]) -> list[list[int]]:
    graph = LaneGraph()
    for tail, head in edges:
        graph.add_edge(tail, head)
    return [[graph.nodes[i] for i in path] for path in graph.simple_paths_root_to_leaf()]


def networkx_paths(edges: list[Edge]) -> list[list[int]]:
    """The baseline's walk: DiGraph in insertion order, roots, then all_simple_paths to leaves."""
    graph = nx.DiGraph()
    for tail, head in edges:
        graph.add_edge(tail, head)
    roots = [v for v, d in graph.in_degree() if d == 0]
    leaves = [v for v, d in graph.out_degree() if d == 0]
    return [path for root in roots for path in nx.all_simple_paths(graph, root, leaves)]


def brute_force(edges: list[Edge]) -> list[list[int]]:
    """Every node sequence without repeats that follows edges from a root to a leaf (a set)."""
    nodes = list(dict.fromkeys(itertools.chain.from_iterable(edges)))
    edge_set = set(edges)
    roots = {v for v in nodes if not any(h == v for _, h in edge_set)}
    leaves = {v for v in nodes if not any(t == v for t, _ in edge_set)}
    found = []
    for length in range(2, len(nodes) + 1):
        for seq in itertools.permutations(nodes, length):
            if (
                seq[0] in roots
                and seq[-1] in leaves
                and all(e in edge_set for e in itertools.pairwise(seq))
            ):
                found.append(list(seq))
    return found


@settings(max_examples=300, deadline=None)
@given(st.one_of(edge_lists(acyclic=True), edge_lists(acyclic=False)))
def test_paths_equal_networkx_in_order_and_a_brute_force_as_a_set(edges: list[Edge]) -> None:
    paths = ours(edges)
    assert paths == networkx_paths(edges)
    assert sorted(paths) == sorted(brute_force(edges))


def test_insertion_order_decides_roots_and_branches() -> None:
    # Two roots (9 before 1) and a fork at 5 (7 inserted before 6).
    edges = [(9, 5), (1, 5), (5, 7), (5, 6)]
    assert ours(edges) == [[9, 5, 7], [9, 5, 6], [1, 5, 7], [1, 5, 6]]


def test_cycles_and_self_loops_never_extend_a_path() -> None:
    # 2 -> 3 -> 2 is a cycle, 3 has a self-loop; the only leaf is 4.
    edges = [(1, 2), (2, 3), (3, 2), (3, 3), (3, 4)]
    assert ours(edges) == [[1, 2, 3, 4]]
    # A graph that is one cycle has no root, hence no path.
    assert ours([(1, 2), (2, 1)]) == []


def test_repeated_edges_are_one_edge() -> None:
    graph = LaneGraph()
    for _ in range(3):
        graph.add_edge("a", "b")
    assert graph.successors == [[1], []] and graph.in_degree == [0, 1]


def ladder(rungs: int) -> LaneGraph:
    """2**rungs root-to-leaf paths: at each rung a choice of two parallel two-edge routes."""
    graph = LaneGraph()
    for k in range(rungs):
        graph.add_edge(("hub", k), ("up", k))
        graph.add_edge(("hub", k), ("down", k))
        graph.add_edge(("up", k), ("hub", k + 1))
        graph.add_edge(("down", k), ("hub", k + 1))
    return graph


def test_the_path_bound_raises_past_the_limit_and_not_at_it() -> None:
    assert len(ladder(4).simple_paths_root_to_leaf(max_paths=16)) == 16
    with pytest.raises(PathLimitError, match="more than 15") as caught:
        ladder(4).simple_paths_root_to_leaf(max_paths=15)
    assert caught.value.max_paths == 15 and isinstance(caught.value, MapDataError)


def test_the_default_bound_stops_a_combinatorial_junction() -> None:
    graph = ladder(17)  # 131,072 paths > MAX_PATHS
    with pytest.raises(PathLimitError):
        graph.simple_paths_root_to_leaf()
    assert MAX_PATHS == 100_000
