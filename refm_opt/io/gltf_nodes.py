"""glTF 2.0 node graph: local and world transforms, parents, and the nodes a skin's skeleton spans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib

from refm_opt import quaternion as quat
from refm_opt.errors import InputError


def node_local_matrix(node: pygltflib.Node) -> np.ndarray:
    """Local 4x4 transform of a node (its ``matrix`` or T * R * S)."""
    if node.matrix is not None and len(node.matrix) == 16:
        return np.array(node.matrix, dtype=float).reshape(4, 4).T  # column-major in the file
    m = np.eye(4)
    r = quat.from_xyzw(np.array(node.rotation if node.rotation is not None else [0, 0, 0, 1], float))
    s = np.array(node.scale if node.scale is not None else [1, 1, 1], float)
    m[:3, :3] = quat.to_matrix(quat.normalize(r)) * s[None, :]
    m[:3, 3] = node.translation if node.translation is not None else [0, 0, 0]
    return m


def node_parents(doc: pygltflib.GLTF2, path: str | Path) -> np.ndarray:
    """Parent node index per node (-1 for scene roots); raises ``InputError`` on cycles or shared children."""
    n = len(doc.nodes)
    parent = -np.ones(n, dtype=np.int64)
    for i, node in enumerate(doc.nodes):
        for c in node.children or []:
            if not 0 <= c < n:
                raise InputError(f"node {i} ({node.name!r}) lists child {c}, which does not exist", path)
            if parent[c] != -1:
                raise InputError(f"node {c} ({doc.nodes[c].name!r}) has two parents", path)
            parent[c] = i
    for i in range(n):
        seen, k = 0, i
        while k != -1:
            k = parent[k]
            seen += 1
            if seen > n:
                raise InputError(f"node hierarchy has a cycle through node {i} ({doc.nodes[i].name!r})", path)
    return parent


def node_world_matrices(doc: pygltflib.GLTF2, parent: np.ndarray) -> np.ndarray:
    """World 4x4 matrices (N, 4, 4) of all nodes in their rest transforms (iterative: any depth)."""
    n = len(doc.nodes)
    local = np.stack([node_local_matrix(nd) for nd in doc.nodes]) if n else np.zeros((0, 4, 4))
    world = np.full((n, 4, 4), np.nan)
    for i in range(n):
        chain = []  # i and its ancestors up to the first one already solved
        k = i
        while k != -1 and np.isnan(world[k, 0, 0]):
            chain.append(k)
            k = int(parent[k])
        for k in reversed(chain):
            world[k] = local[k] if parent[k] == -1 else world[int(parent[k])] @ local[k]
    return world


def decompose(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Translation (3,), rotation quaternion (4,) and per-axis scale (3,) of an affine 4x4 matrix."""
    t = m[:3, 3].copy()
    a = m[:3, :3]
    u, s, vt = np.linalg.svd(a)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    scale = np.linalg.norm(a, axis=0)
    return t, quat.from_matrix(r), scale


def skeleton_nodes(doc: pygltflib.GLTF2, skin_joints: list[int], parent: np.ndarray, what: str,
                   path: str | Path) -> tuple[int, list[int]]:
    """The skeleton's root node and its nodes in depth-first order (parents first): the skin's joints with the
    nodes between them, under their lowest common ancestor when they form several trees (``what`` names the
    skin in messages)."""
    members = set(skin_joints)
    tops = []
    for j in skin_joints:
        k, chain = int(parent[j]), []
        while k != -1 and k not in members:
            chain.append(k)
            k = int(parent[k])
        if k == -1:
            tops.append(j)
        else:
            members.update(chain)
    if len(tops) > 1:
        ancestors = [set() for _ in tops]
        for a, t in zip(ancestors, tops):
            k = int(parent[t])
            while k != -1:
                a.add(k)
                k = int(parent[k])
        common = set.intersection(*ancestors)
        if not common:
            raise InputError(f"{what} joints form {len(tops)} separate trees with no common parent", path)
        lca = max(common, key=lambda n: len([1 for _ in _ancestor_iter(parent, n)]))
        for t in tops:
            k = int(parent[t])
            while k != lca:
                members.add(k)
                k = int(parent[k])
        members.add(lca)
        root = lca
    else:
        root = tops[0]
    order: list[int] = []
    stack = [root]
    while stack:
        n = stack.pop()
        if n in members:
            order.append(n)
        stack.extend(reversed(doc.nodes[n].children or []))
    missing = members.difference(order)
    if missing:
        raise InputError(f"skin joints {sorted(missing)} are not below the skeleton root node {root}", path)
    return root, order


def _ancestor_iter(parent: np.ndarray, n: int):
    k = int(parent[n])
    while k != -1:
        yield k
        k = int(parent[k])
