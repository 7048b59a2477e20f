"""Metrics, benchmark and comparison scripts (imports ``refm_opt`` and ``learned``)."""
