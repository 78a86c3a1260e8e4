"""Learned trees as flat arrays, and the walker that predicts with them.

A tree in a .hfa file is nested text; here it becomes scikit-learn's own layout: node i tests
``x[feature[i]] <= threshold[i]`` and goes to ``left[i]`` or ``right[i]``; a leaf has
``left[i] == -1`` and a next-state distribution ``value[i]`` over the HFA's states. The walker
compares the float32-cast feature value with the float64 threshold, exactly as scikit-learn's
``DecisionTreeClassifier`` does, so a loaded tree predicts what the fitted classifier predicted.

The arrays are checked before any prediction (BAD-INPUTS 50): children in range and pointing
forward, no node shared, feature indices in range, finite thresholds, leaf rows that are
distributions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hitab_dsl.language import ast
from hitab_dsl.model import model as m

LEAF = -1


@dataclass(frozen=True)
class TreeArrays:
    feature: np.ndarray  # int64, column index; -1 at leaves
    threshold: np.ndarray  # float64; 0 at leaves
    left: np.ndarray  # int64; -1 at leaves
    right: np.ndarray  # int64; -1 at leaves
    value: np.ndarray  # float64 (nodes, states): next-state distribution at leaves
    samples: np.ndarray  # int64, examples that reached a leaf (-1 unknown)

    @property
    def node_count(self) -> int:
        return int(self.feature.shape[0])

    def leaf_of(self, x: np.ndarray) -> int:
        """The leaf one feature vector reaches (float32 comparison, like scikit-learn)."""
        x32 = np.asarray(x, dtype=np.float32)
        node = 0
        left, right, feature, threshold = self.left, self.right, self.feature, self.threshold
        while left[node] != LEAF:
            node = left[node] if x32[feature[node]] <= threshold[node] else right[node]
        return int(node)

    def leaves_of(self, X: np.ndarray) -> np.ndarray:
        """Leaves for many vectors at once (one row each), vectorised level by level."""
        X32 = np.asarray(X, dtype=np.float32)
        nodes = np.zeros(X32.shape[0], dtype=np.int64)
        rows = np.arange(X32.shape[0])
        active = self.left[nodes] != LEAF
        while active.any():
            n = nodes[active]
            go_left = X32[rows[active], self.feature[n]] <= self.threshold[n]
            nodes[active] = np.where(go_left, self.left[n], self.right[n])
            active = self.left[nodes] != LEAF
        return nodes

    def proba(self, X: np.ndarray) -> np.ndarray:
        return self.value[self.leaves_of(X)]

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Index of the most likely next state; ties go to the lowest index (as np.argmax)."""
        return np.argmax(self.proba(X), axis=1)


class InvalidTree(ValueError):
    """A learned tree's arrays are structurally broken; the message says where."""


def from_ast(root: ast.TreeNode, hfa: m.HfaDef) -> TreeArrays:
    """Flatten a parsed tree in pre-order (the order scikit-learn numbers its nodes)."""
    states = list(hfa.states)
    index = {s: i for i, s in enumerate(states)}
    feature: list[int] = []
    threshold: list[float] = []
    left: list[int] = []
    right: list[int] = []
    values: list[np.ndarray] = []
    samples: list[int] = []
    # Explicit stack: (node, slot of the parent that points at it).
    stack: list[tuple[ast.TreeNode, tuple[list[int], int] | None]] = [(root, None)]
    while stack:
        node, slot = stack.pop()
        me = len(feature)
        if slot is not None:
            slot[0][slot[1]] = me
        row = np.zeros(len(states))
        if isinstance(node, ast.Split):
            column = m.column_of(hfa, node.feature)
            if column is None:
                raise InvalidTree(f"tree tests `{node.feature.name.text}`, which hfa "
                                  f"`{hfa.name}` does not observe")
            feature.append(column.index)
            threshold.append(node.threshold.value)
            left.append(LEAF)
            right.append(LEAF)
            values.append(row)
            samples.append(-1)
            stack.append((node.right, (right, me)))
            stack.append((node.left, (left, me)))
        else:
            for p in node.distribution:
                if p.state.text not in index:
                    raise InvalidTree(f"leaf names `{p.state.text}`, not a state of `{hfa.name}`")
                row[index[p.state.text]] = p.probability.value
            feature.append(LEAF)
            threshold.append(0.0)
            left.append(LEAF)
            right.append(LEAF)
            values.append(row)
            samples.append(node.samples if node.samples is not None else -1)
    arrays = TreeArrays(np.array(feature, dtype=np.int64), np.array(threshold, dtype=np.float64),
                        np.array(left, dtype=np.int64), np.array(right, dtype=np.int64),
                        np.array(values, dtype=np.float64).reshape(len(feature), len(states)),
                        np.array(samples, dtype=np.int64))
    check(arrays, len(hfa.columns))
    return arrays


def check(tree: TreeArrays, n_features: int) -> None:
    """Raise InvalidTree unless the arrays form one proper binary tree rooted at node 0."""
    n = tree.node_count
    if n == 0:
        raise InvalidTree("a tree needs at least one node")
    for name in ("threshold", "left", "right", "value", "samples"):
        if getattr(tree, name).shape[0] != n:
            raise InvalidTree(f"`{name}` has {getattr(tree, name).shape[0]} rows for {n} nodes")
    parents = np.zeros(n, dtype=np.int64)
    for i in range(n):
        l, r = int(tree.left[i]), int(tree.right[i])
        if (l == LEAF) != (r == LEAF):
            raise InvalidTree(f"node {i} has one child")
        if l == LEAF:
            row = tree.value[i]
            if not np.all(np.isfinite(row)) or (row < 0).any() or abs(row.sum() - 1.0) > 1e-6:
                raise InvalidTree(f"leaf {i} is not a probability distribution")
            continue
        for child in (l, r):
            if not i < child < n:
                raise InvalidTree(f"node {i} points to node {child}: children must come after "
                                  f"their parent and lie in 0..{n - 1}")
            parents[child] += 1
        if not 0 <= tree.feature[i] < n_features:
            raise InvalidTree(f"node {i} tests feature {tree.feature[i]}; the HFA has "
                              f"{n_features}")
        if not np.isfinite(tree.threshold[i]):
            raise InvalidTree(f"node {i} has a non-finite threshold")
    if parents[0] != 0 or (parents[1:] != 1).any():
        shared = [i for i in range(1, n) if parents[i] != 1]
        raise InvalidTree(f"nodes {shared[:5]} have {parents[shared[0]]} parents; each node but "
                          "the root has exactly one")
