"""Batch retargeting: ``items`` (what to do) -> ``fingerprint`` (config hashes, resume) -> ``runner`` (local
pool or Ray, ``worker`` per item) -> ``summary``; ``command`` is ``refm batch``."""
