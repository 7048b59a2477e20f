"""Learned parts (torch): the semantic encoder (E_sem, Sem_sim) and, later, the refinement field.

Imports ``refm_opt``, never the reverse; plugs into it through the
``refm.plugins`` entry point (``learned.plugin``). Data flow of the encoder:
``character_pool`` (with ``body_variants``) + clips --``training_set``--> windows of body positions
--``features``--> ``encoder`` --``contrastive``/``train_encoder``-->
``checkpoint`` --``semantic``/``casadi_embedding``--> E_sem and Sem_sim; ``heldout`` measures it (also on
the held-out body family, ``character_pool.heldout_bodies``).
"""
