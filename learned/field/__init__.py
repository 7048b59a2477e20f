"""The learned refinement field (the accelerator): a torch model that gives the solver a descent direction
from one forward pass instead of the energy's gradient.

``inputs`` turns a solver step (current motion, initial motion, target rig and mesh, source embeddings,
step index) into tensors; ``model`` is the spatio-temporal graph transformer; ``provider`` is the
``refm_opt.solver.DirectionProvider`` that runs it (no gradient anywhere)."""
