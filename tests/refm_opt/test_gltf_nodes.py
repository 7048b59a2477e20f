"""glTF node graph: world matrices at any depth, parents checked."""

import numpy as np
import pygltflib
import pytest

from refm_opt.errors import InputError
from refm_opt.io.gltf_nodes import node_parents, node_world_matrices


def _chain(n: int) -> pygltflib.GLTF2:
    nodes = [pygltflib.Node(name=f"n{i}", translation=[0.0, 1.0, 0.0], children=[i + 1] if i + 1 < n else [])
             for i in range(n)]
    return pygltflib.GLTF2(nodes=nodes)


def test_world_matrices_of_a_5000_deep_chain_without_recursion():
    doc = _chain(5000)
    world = node_world_matrices(doc, node_parents(doc, "deep.gltf"))
    np.testing.assert_allclose(world[:, 1, 3], np.arange(1, 5001))


def test_cycles_and_shared_children_are_refused():
    doc = _chain(3)
    doc.nodes[2].children = [0]
    with pytest.raises(InputError, match="cycle|two parents"):
        node_parents(doc, "c.gltf")
