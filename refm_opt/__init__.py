"""ReFM retargeting toolkit: the classical core (no torch at import time).

Data flow::

    source file --io--> Motion on source Skeleton --mapping--> canonical topology
      --canonicalise--> init (copy | ik) on target --energy + solver--> refined
      --de-canonicalise--> Motion on target Skeleton --io--> BVH / GLB
"""

__version__ = "0.1.0"
