"""The meshes of a file merged into one character, as the glTF and FBX readers collect them."""

from __future__ import annotations

import numpy as np

from refm_opt.skeleton import Character, Skeleton


def rigid_binding(num_vertices: int, joint: int) -> tuple[np.ndarray, np.ndarray]:
    """Joints (V, 1) and weights (V, 1) binding every vertex of an unskinned mesh fully to ``joint``."""
    return np.full((num_vertices, 1), joint, dtype=np.int64), np.ones((num_vertices, 1))


class MergedMesh:
    """Accumulates mesh parts (world vertices, triangles, top-k skin) and makes one ``Character`` of them."""

    def __init__(self) -> None:
        self.vertices: list[np.ndarray] = []
        self.faces: list[np.ndarray] = []
        self.joints: list[np.ndarray] = []
        self.weights: list[np.ndarray] = []
        self.count = 0

    def add(self, vertices: np.ndarray, triangles: np.ndarray, joints: np.ndarray, weights: np.ndarray) -> None:
        """One part: vertices (V, 3) world, triangles (F, 3) indexing them, joints and weights (V, K)."""
        self.vertices.append(vertices)
        self.faces.append(triangles + self.count)
        self.joints.append(joints)
        self.weights.append(weights)
        self.count += vertices.shape[0]

    def character(self, name: str, skeleton: Skeleton) -> Character:
        """All parts as one character."""
        return Character(name, skeleton, np.concatenate(self.vertices), np.concatenate(self.faces),
                         np.concatenate(self.joints), np.concatenate(self.weights))
